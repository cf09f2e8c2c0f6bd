"""Timing variants in interleaved rounds: the shared loop of the layout benchmarks.

Each round runs every variant once, in an order shuffled by the round's number, so a
machine's drift (another process, thermal state) falls on all variants alike; a variant
is timed in CPU seconds of this process (one torch thread), after a warm-up.

    >>> ms = interleaved_ms({"a": lambda: None, "b": lambda: None}, rounds=2, calls=3)
    >>> sorted(ms), [len(v) for v in ms.values()]
    (['a', 'b'], [2, 2])
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["interleaved_ms", "median", "ratio_table", "emit"]


def interleaved_ms(
    variants: dict[str, Callable[[], object]], rounds: int, calls: int, warmup: int = 3
) -> dict[str, list[float]]:
    """CPU milliseconds per call of each variant, one value a round."""
    ms: dict[str, list[float]] = {k: [] for k in variants}
    for r in range(rounds):
        order = list(variants)
        random.Random(r).shuffle(order)
        for name in order:
            for _ in range(warmup):
                variants[name]()
            t = time.process_time()
            for _ in range(calls):
                variants[name]()
            ms[name].append((time.process_time() - t) / calls * 1e3)
    return ms


def median(values: list[float]) -> float:
    """The middle value (the upper of the two middle ones for an even count)."""
    return sorted(values)[len(values) // 2]


def ratio_table(ms: dict[str, list[float]], base: str, what: str) -> str:
    """A markdown table of each variant's median, its rounds and its speed vs ``base``."""
    lines = [f"| variant | {what}, median | rounds | speed vs {base} |", "|---|---:|---|---:|"]
    for name, v in ms.items():
        rounds = ", ".join(f"{x:.1f}" for x in v)
        lines.append(
            f"| {name} | {median(v):.1f} | {rounds} | {median(ms[base]) / median(v):.2f}x |"
        )
    return "\n".join(lines)


def emit(lines: list[str], out: Path | None) -> None:
    """Print a report's lines, and write them to ``out`` (markdown) when given."""
    text = "\n".join(lines)
    print(text)
    if out:
        out.write_text(text + "\n")
