"""Reading files for the push tests: the factories' plate crack, sampled evenly."""

from __future__ import annotations

from pathlib import Path

from tests.factories import ACK_TRUE_C, ACK_TRUE_M, plate_crack, plate_cycles_to

OFFSETS = (0.0004, -0.0003, 0.0002, -0.0001, 0.0003, -0.0004, 0.0001, 0.0, -0.0002, 0.0002)


def readings(n: int, component: str = "c1", until_m: float = 0.03) -> list[tuple[str, float, float]]:
    """``n`` readings of one plate crack up to ``until_m``: (component, cycles, value)."""
    end = plate_cycles_to(until_m, ACK_TRUE_M, ACK_TRUE_C)
    out = []
    for i in range(n):
        cycles = round(end * (i + 1) / n, 3)
        out.append((component, cycles, round(plate_crack(cycles) + OFFSETS[i % len(OFFSETS)], 7)))
    return out


def write_csv(path: Path, rows: list[tuple[str, float, float]], ids: bool = False) -> Path:
    lines = ["component,cycles,value" + (",id" if ids else "")]
    for i, (comp, cycles, value) in enumerate(rows):
        lines.append(f"{comp},{cycles!r},{value!r}" + (f",insp-{i}" if ids else ""))
    path.write_text("\n".join(lines) + "\n")
    return path
