"""This machine's speed now: a fixed pure-Python loop and a fixed numpy product.

    python benchmarks/speed_reference.py

Prints the median of 5 runs of each (seconds). Run it beside a timing (before and after a
reproduction, say): on a shared machine the same work takes a third longer at some hours, and
this says which hour a number comes from.
"""

from __future__ import annotations

import statistics
import time

import numpy as np


def loop() -> float:
    t = time.perf_counter()
    s = 0
    for i in range(2_000_000):
        s += i * i
    return time.perf_counter() - t


a = np.random.default_rng(0).random((400, 400))


def mat() -> float:
    t = time.perf_counter()
    for _ in range(20):
        a @ a
    return time.perf_counter() - t


if __name__ == "__main__":
    print(
        f"speed reference: python loop {statistics.median(loop() for _ in range(5)):.3f} s, "
        f"numpy 20 x 400^3 matmul {statistics.median(mat() for _ in range(5)):.3f} s"
    )
