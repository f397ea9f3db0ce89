"""A design step of the analytic model on a quiet and on a busy machine, with numba's OpenMP
threads spinning between kernels (libgomp's default) or asleep (``OMP_WAIT_POLICY=PASSIVE``).

The step is bench/analytic.py's first case (64x64 bars, 3 perspective views of 128x128 px,
``logistic``, forward and gradient). Each measurement is a fresh process (the policy is read when
the first parallel kernel starts) timing :data:`BURSTS` bursts of steps and reporting their median
per step; the policies alternate over :data:`ROUNDS` rounds, beside 0 and then ``--busy`` processes
that only spin on the CPU. ``ratio`` is the policy's median over the default's, at the same load.

    python bench/wait_policy.py [--json] [--busy N] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
POLICIES = {"default": None, "passive": "PASSIVE"}
ROUNDS = 3
BURSTS, BURST_SECONDS = 9, 0.3


def child(bursts: int) -> float:
    """The median over ``bursts`` bursts of the mean time (ms) of a step, after warming up."""
    sys.path.insert(0, str(HERE))
    from analytic import K_H, STEP, problem

    rng = np.random.default_rng(0)
    prob = problem(64, 3, 128, rng)
    h, c = rng.uniform(0, K_H, (64, 64)), rng.uniform(0, 1, (64, 64, 3))
    for _ in range(5):
        prob.loss_grad(h, c, STEP)
    per_step = []
    for _ in range(bursts):
        count, start = 0, time.perf_counter()
        while count == 0 or time.perf_counter() - start < BURST_SECONDS:
            prob.loss_grad(h, c, STEP)
            count += 1
        per_step.append(1e3 * (time.perf_counter() - start) / count)
    return float(np.median(per_step))


def measure(policy: str | None, bursts: int) -> float:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if policy is not None:
        env["OMP_WAIT_POLICY"] = policy
    out = subprocess.run([sys.executable, __file__, "--child", str(bursts)], env=env, check=True,
                         capture_output=True, text=True)
    return float(out.stdout.split()[-1])


@contextmanager
def busy(n: int):
    """``n`` processes that keep a core busy each, for the duration."""
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for p in spinners:
            p.kill()
            p.wait()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="one JSON object per load and policy")
    p.add_argument("--busy", type=int, default=3, help="busy processes of the loaded runs (default 3)")
    p.add_argument("--quick", action="store_true", help="one round of one burst (checks that the bench runs)")
    p.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child is not None:
        print(child(args.child))
        return
    rounds, bursts = (1, 1) if args.quick else (ROUNDS, BURSTS)
    if not args.json:
        print("| busy processes | policy | ms a step (median of rounds) | ratio to the default |\n|---|---|---|---|")
    for load in (0, args.busy):
        with busy(load):
            times = {name: [] for name in POLICIES}
            for _ in range(rounds):
                for name, policy in POLICIES.items():
                    times[name].append(measure(policy, bursts))
        base = float(np.median(times["default"]))
        for name in POLICIES:
            ms = float(np.median(times[name]))
            row = {"case": "64x64 bars, 3 views of 128x128", "busy_processes": load, "policy": name,
                   "ms_step": round(ms, 2), "ms_rounds": [round(t, 2) for t in times[name]],
                   "ratio": round(ms / base, 2), "cpus": len(os.sched_getaffinity(0))}
            print(json.dumps(row) if args.json else f"| {load} | {name} | {ms:.2f} | {ms / base:.2f} |", flush=True)


if __name__ == "__main__":
    main()
