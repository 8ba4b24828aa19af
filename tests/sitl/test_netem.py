"""The link impairment model (sitl/netem.py): pure, seeded, in simulated time."""

from __future__ import annotations

import math

import pytest

from missionfile import MissionFileError, loads
from sitl.autopilot_config import load_shell
from sitl.netem import (
    UNIFORMS_PER_DATAGRAM,
    Direction,
    Fate,
    NetemConfig,
    NetemPath,
    NetemQueue,
    enqueue,
    fate,
    latency_at,
    release,
)


def run_path(cfg: NetemConfig, n: int, seed: int = 1, period_us: int = 10_000) -> list[tuple[int, int]]:
    """Submit datagram i at i * period; release at every period; (release time, i) in order."""
    path = NetemPath(cfg, seed, 0, Direction.OUT)
    out: list[tuple[int, int]] = []
    t = 0
    for i in range(n):
        t = i * period_us
        out += [(t, h.payload) for h in path.due(t)]
        path.submit(t, i)
        out += [(t, h.payload) for h in path.due(t)]
    for k in range(1, 2000):  # drain
        tk = t + k * period_us
        out += [(tk, h.payload) for h in path.due(tk)]
        if not path.in_flight:
            break
    return out


def test_a_perfect_link_delivers_everything_at_once_in_order() -> None:
    out = run_path(NetemConfig(), 200)
    assert out == [(i * 10_000, i) for i in range(200)]
    assert not NetemConfig().active


def test_latency_holds_each_datagram_exactly_that_long_in_sim_time() -> None:
    out = run_path(NetemConfig(latency_s=0.05), 100)
    assert out == [(i * 10_000 + 50_000, i) for i in range(100)]


def test_a_latency_schedule_delays_each_datagram_by_the_step_in_force_when_it_was_sent() -> None:
    cfg = NetemConfig(latency_steps=((0.1, 0.05), (0.2, 0.0)))
    assert cfg.active and [latency_at(cfg, t) for t in (0, 99_999, 100_000, 199_999, 200_000)] == [
        0.0, 0.0, 0.05, 0.05, 0.0,
    ]  # fmt: skip
    out = run_path(cfg, 30)
    sent = {i: i * 10_000 for i in range(30)}
    delays = {i: t - sent[i] for t, i in out}
    assert [delays[i] for i in range(30)] == [0] * 10 + [50_000] * 10 + [0] * 10
    # the step down lets the datagrams sent after it overtake the held ones
    order = [i for _, i in out]
    assert order.index(20) < order.index(19)


def test_latency_between_releases_is_rounded_up_to_the_next_release() -> None:
    out = run_path(NetemConfig(latency_s=0.025), 10)
    assert out == [(i * 10_000 + 30_000, i) for i in range(10)]


def test_loss_rate_stays_within_binomial_bounds_for_several_seeds() -> None:
    n, p = 20_000, 0.05
    sigma = math.sqrt(n * p * (1 - p))
    for seed in (1, 2, 3):
        out = run_path(NetemConfig(loss_probability=p), n, seed=seed)
        lost = n - len(out)
        assert abs(lost - n * p) < 4 * sigma, (seed, lost)
        got = [i for _, i in out]
        assert got == sorted(got), "loss alone never reorders"


def test_the_same_seed_gives_the_same_fates_and_another_seed_others() -> None:
    cfg = NetemConfig(latency_s=0.02, jitter_s=0.01, loss_probability=0.1, duplicate_probability=0.1)
    a = run_path(cfg, 500, seed=7)
    assert a == run_path(cfg, 500, seed=7)
    assert a != run_path(cfg, 500, seed=8)
    # each direction and each link has a stream of its own
    p_out = NetemPath(cfg, 7, 0, Direction.OUT)
    p_in = NetemPath(cfg, 7, 0, Direction.IN)
    p_other = NetemPath(cfg, 7, 1, Direction.OUT)
    draws = [p._rng.random(UNIFORMS_PER_DATAGRAM).tolist() for p in (p_out, p_in, p_other)]
    assert draws[0] != draws[1] and draws[0] != draws[2]


def test_duplicates_arrive_twice_at_the_rate_asked() -> None:
    n, p = 10_000, 0.1
    out = run_path(NetemConfig(duplicate_probability=p), n)
    extra = len(out) - n
    assert abs(extra - n * p) < 4 * math.sqrt(n * p * (1 - p))
    assert sorted({i for _, i in out}) == list(range(n))


def test_jitter_spreads_the_delay_within_its_bounds_and_can_reorder() -> None:
    cfg = NetemConfig(latency_s=0.03, jitter_s=0.02)
    out = run_path(cfg, 2000, period_us=1000)
    delays = [t - i * 1000 for t, i in out]
    assert min(delays) >= 10_000 and max(delays) <= 50_000
    order = [i for _, i in out]
    assert order != sorted(order), "datagrams 1 ms apart with +-20 ms of jitter overtake each other"


def test_a_reordered_datagram_is_overtaken_by_the_next_ones() -> None:
    out = run_path(NetemConfig(reorder_probability=0.2), 2000)
    order = [i for _, i in out]
    assert sorted(order) == list(range(2000))
    late = [(t, i) for t, i in out if t != i * 10_000]
    assert 300 < len(late) < 500  # about 20 %
    assert all(t == i * 10_000 + 20_000 for t, i in late), "held 15 ms: out at the second release after"


def test_fate_is_a_pure_function_of_its_uniforms() -> None:
    cfg = NetemConfig(latency_s=0.01, jitter_s=0.004, loss_probability=0.5, duplicate_probability=0.5)
    assert fate(cfg, [0.49, 0.0, 0.9, 0.5, 0.5]).lost
    assert fate(cfg, [0.5, 0.9, 0.9, 0.5, 0.5]) == Fate((10_000,))
    assert fate(cfg, [0.5, 0.1, 0.9, 0.0, 1.0]) == Fate((6_000, 14_000))
    assert fate(NetemConfig(jitter_s=0.01), [0.0, 1.0, 1.0, 0.0, 0.0]) == Fate((0,)), "delay clipped at 0"


def test_the_queue_releases_by_delivery_time_then_submission_order() -> None:
    q = NetemQueue()
    q = enqueue(q, 0, Fate((30,)), "a")
    q = enqueue(q, 5, Fate((10,)), "b")  # due at 15, before a
    q = enqueue(q, 10, Fate((20, 20)), "c")  # two copies due at 30, after a
    q = enqueue(q, 10, Fate(()), "lost")
    q, out = release(q, 14)
    assert out == ()
    q, out = release(q, 30)
    assert [h.payload for h in out] == ["b", "a", "c", "c"]
    assert q.items == ()


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("loss_probability = 1.5", "loss_probability: must be a probability in [0, 1] (got 1.5)"),
        ("duplicate_probability = -0.1", "duplicate_probability: must be a probability in [0, 1]"),
        ("reorder_probability = nan", "reorder_probability: must be finite"),
        ("latency_s = -0.01", "latency_s: must be a time in [0, 10] s"),
        ("jitter_s = 11.0", "jitter_s: must be a time in [0, 10] s"),
        ("latncy_s = 0.05", "[link] latncy_s: unknown key (known keys: bind_host"),
        ("latency_steps = [[5.0]]", "latency_steps[0]: must have 2 elements (got 1)"),
        ("latency_steps = [[5.0, 0.1], [5.0, 0.0]]", "latency_steps[1]: t_s must be >= 0 and after the step"),
        ("latency_steps = [[-1.0, 0.1]]", "latency_steps[0]: t_s must be >= 0"),
        ("latency_steps = [[5.0, 12.0]]", "latency_steps[0]: latency_s must be in [0, 10] s (got 12.0)"),
        ('latency_steps = [[5.0, "x"]]', "latency_steps[0][1]: must be a number"),
        ("latency_steps = 0.1", "latency_steps: must be an array"),
    ],
)
def test_bad_impairment_keys_are_refused_naming_the_file_and_the_key(text: str, needle: str) -> None:
    with pytest.raises(MissionFileError) as err:
        load_shell(loads(f"[link]\n{text}\n", source="impaired.toml"))
    assert str(err.value).startswith("impaired.toml: [link]") and needle in str(err.value)


def test_impairment_keys_sit_beside_the_socket_keys_of_link() -> None:
    shell = load_shell(loads('[link]\nhost = "127.0.0.1"\nlatency_s = 0.05\nloss_probability = 0.01\n'))
    assert shell.netem == NetemConfig(latency_s=0.05, loss_probability=0.01) and shell.netem.active
    assert shell.link.host == "127.0.0.1"
