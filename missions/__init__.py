"""The test range: mission files, the runner, scores, figures, replay and campaigns."""
