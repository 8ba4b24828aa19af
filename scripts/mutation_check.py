"""Mutation check: plant known faults in the hand-optimised code and see whether the tests notice.

    .venv/bin/python scripts/mutation_check.py [--keep]

Each fault is planted on a temporary copy of the repository (the files git tracks, plus untracked
files that are not ignored, as they are in the working tree now); the working tree is never
written. For each one the relevant tests run on the copy (``python -m pytest -x`` with the copy
first on the import path; the script checks that the copy's packages are the ones imported).
A fault the tests fail on is KILLED; one they pass is SURVIVED. Exit status 0 only if every fault
was planted and killed.

The faults (docs/RESULTS.md, "Reference-checked fast paths"):

a. ``sitl/dynamics.py:step``: stage 3's drag computed from the stage-2 velocity;
b. ``sitl/dynamics.py:step``: stage 4's motor lag taken at the mid-step value (stage 2/3's);
c. ``companion/flight.py:flight_step``: two arguments of the ``FlightState`` it builds swapped
   (``last_p_e_norm_m`` and ``last_rel_speed_m_s``, both floats);
d. ``companion/homing.py`` (``tilt_rates``, homing_step's (37) stage): one entry of R_hat's inverse in (37) wrong (R12 for R11);
e. ``sitl/kernel.py:pid_steps``: the first step's rate derivative not zeroed (the compiled tick
   parts from the interpreted one only there: tests/sitl/test_kernel.py compares them bit for bit).
"""

from __future__ import annotations

import argparse
import ast
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class PlantError(RuntimeError):
    """The code no longer has the shape the fault expects: update the mutation."""


@dataclass(frozen=True)
class Fault:
    name: str
    path: str
    plant: Callable[[str], str]
    tests: tuple[str, ...]


# ---------------------------------------------------------------- the faults
def _dynamics_block(src: str, start: str, end: str) -> tuple[int, int]:
    i = src.find(start)
    j = src.find(end, i + 1)
    if i < 0 or j < 0:
        raise PlantError(f"sitl/dynamics.py: no block between {start!r} and {end!r}")
    return i, j


def stage3_drag_from_stage2_velocity(src: str) -> str:
    i, j = _dynamics_block(src, "# stage 3", "# stage 4")
    block, n = re.subn(
        r"ux, uy, uz = vx3 - wnx, vy3 - wny, vz3 - wnz",
        "ux, uy, uz = vx2 - wnx, vy2 - wny, vz2 - wnz",
        src[i:j],
    )
    if n != 1:
        raise PlantError("sitl/dynamics.py: stage 3's air-relative velocity line not found")
    return src[:i] + block + src[j:]


def stage4_motor_lag_from_mid_step(src: str) -> str:
    i, j = _dynamics_block(src, "# stage 4", "s = dt_s / 6.0")
    block, n = re.subn(r"\b(o[TLMN]) \* e1\b", r"\1 * eh", src[i:j])
    if n != 4:
        raise PlantError(f"sitl/dynamics.py: expected 4 stage-4 lag factors '* e1', found {n}")
    return src[:i] + block + src[j:]


def swap_flight_state_arguments(src: str, a: str = "last_p_e_norm_m", b: str = "last_rel_speed_m_s") -> str:
    """Swap the values given for fields ``a`` and ``b`` where flight_step builds its FlightState
    (positionally through ``_make_state`` in field order, or by keyword)."""
    tree = ast.parse(src)
    fields = next(
        [s.target.id for s in node.body if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)]
        for node in ast.walk(tree)
        if isinstance(node, ast.ClassDef) and node.name == "FlightState"
    )
    step_fn = next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == "flight_step")
    calls = [
        n
        for n in ast.walk(step_fn)
        if isinstance(n, ast.Call)
        and isinstance(n.func, ast.Name)
        and n.func.id in ("_make_state", "FlightState")
    ]
    if len(calls) != 1:
        raise PlantError(
            f"companion/flight.py: expected one FlightState construction in flight_step, found {len(calls)}"
        )
    (call,) = calls
    kw = {k.arg: k.value for k in call.keywords}
    if a in kw and b in kw:
        na, nb = kw[a], kw[b]
    elif len(call.args) == len(fields):
        na, nb = call.args[fields.index(a)], call.args[fields.index(b)]
    else:
        raise PlantError(
            "companion/flight.py: FlightState built neither fully positionally nor with both keywords"
        )
    lines = src.splitlines(keepends=True)
    offsets = [0]
    for line in lines:
        offsets.append(offsets[-1] + len(line))

    def span(node: ast.expr) -> tuple[int, int]:
        assert node.end_lineno is not None and node.end_col_offset is not None
        return offsets[node.lineno - 1] + node.col_offset, offsets[node.end_lineno - 1] + node.end_col_offset

    (sa, ea), (sb, eb) = sorted([span(na), span(nb)])
    ta, tb = src[sa:ea], src[sb:eb]
    if ta == tb:
        raise PlantError("companion/flight.py: the two arguments are the same expression")
    return src[:sa] + tb + src[ea:sb] + ta + src[eb:]


def homing_r_hat_inverse_transposed(src: str) -> str:
    old = "(r21 * bx_ - r11 * by_) / det"
    if src.count(old) != 1:
        raise PlantError("companion/homing.py: the (37) R_hat inverse line not found")
    return src.replace(old, "(r21 * bx_ - r12 * by_) / det")


def kernel_first_derivative_not_zeroed(src: str) -> str:
    old = "            if not has_prev:\n                prev = meas  # the first step's derivative is zero\n"
    if src.count(old) != 1:
        raise PlantError("sitl/kernel.py: pid_steps' first-step derivative lines not found")
    return src.replace(old, "")


DYNAMICS_TESTS = ("tests/sitl/test_dynamics_reference.py", "tests/sitl/test_dynamics.py")
FLIGHT_TESTS = (
    "tests/companion/test_flight_state_reference.py",
    "tests/companion/test_flight_closed_loop.py",
    "tests/companion/test_supervisor.py",
    "tests/companion/test_core.py",
)
FAULTS = (
    Fault(
        "a: stage-3 drag from the stage-2 velocity",
        "sitl/dynamics.py",
        stage3_drag_from_stage2_velocity,
        DYNAMICS_TESTS,
    ),
    Fault(
        "b: stage-4 motor lag at the mid-step value",
        "sitl/dynamics.py",
        stage4_motor_lag_from_mid_step,
        DYNAMICS_TESTS,
    ),
    Fault(
        "c: FlightState arguments swapped in flight_step",
        "companion/flight.py",
        swap_flight_state_arguments,
        FLIGHT_TESTS,
    ),
    Fault(
        "d: (37) with a wrong entry of R_hat's inverse",
        "companion/homing.py",
        homing_r_hat_inverse_transposed,
        ("tests/companion/test_homing_reference.py", "tests/companion/test_homing.py"),
    ),
    Fault(
        "e: the compiled pid tick's first step without its zero derivative",
        "sitl/kernel.py",
        kernel_first_derivative_not_zeroed,
        ("tests/sitl/test_kernel.py",),
    ),
)


# ---------------------------------------------------------------- the shell
def _tree_files() -> list[str]:
    out = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        check=True,
        capture_output=True,
    ).stdout.decode()
    return [f for f in out.split("\0") if f and (ROOT / f).is_file()]


def _copy_tree(dest: Path) -> None:
    for rel in _tree_files():
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, target)


def _env(copy: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env["HYPOTHESIS_PROFILE"] = "mutation"  # tests/conftest.py: no shrinking, only the verdict
    return env


def _check_imports_from(copy: Path) -> None:
    code = "import sitl.dynamics, companion.flight; print(sitl.dynamics.__file__); print(companion.flight.__file__)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=copy, env=_env(copy), capture_output=True, text=True, check=True
    )
    for line in out.stdout.split():
        if not Path(line).resolve().is_relative_to(copy.resolve()):
            raise SystemExit(f"the copy's packages are not the ones imported ({line}): refusing to judge")


def run_fault(fault: Fault, keep: bool) -> str:
    copy = Path(tempfile.mkdtemp(prefix="deckland-mutant-"))
    try:
        _copy_tree(copy)
        _check_imports_from(copy)
        target = copy / fault.path
        before = target.read_text()
        after = fault.plant(before)
        if after == before:
            raise PlantError(f"{fault.path}: planting changed nothing")
        target.write_text(after)
        cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *fault.tests]
        res = subprocess.run(cmd, cwd=copy, env=_env(copy), capture_output=True, text=True)
        tail = [ln for ln in res.stdout.splitlines() if ln.startswith(("FAILED", "ERROR"))][:1]
        if res.returncode == 1:
            return "KILLED" + (f"  ({tail[0]})" if tail else "")
        if res.returncode == 0:
            return "SURVIVED"
        return f"BROKEN (pytest exit {res.returncode}):\n{res.stdout[-2000:]}{res.stderr[-2000:]}"
    finally:
        if keep:
            print(f"  copy kept at {copy}")
        else:
            shutil.rmtree(copy, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keep", action="store_true", help="keep the mutated copies (printed)")
    args = ap.parse_args(argv)
    ok = True
    for fault in FAULTS:
        try:
            verdict = run_fault(fault, args.keep)
        except PlantError as exc:
            verdict = f"NOT PLANTED: {exc}"
        print(f"{fault.name:52s} {verdict}", flush=True)
        ok = ok and verdict.startswith("KILLED")
    print("all faults killed" if ok else "some faults were not killed")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
