"""A component's lives on the asset page (SPEC §8): its renewals and reconfigurations, as a
table and as marks on the crack chart."""

from __future__ import annotations

from dataclasses import dataclass
from html import escape
from typing import Any

from app.ui.pages.shell import cycles_text, json_data


@dataclass(frozen=True)
class ComponentLives:
    """What the asset page shows of a component's lives: its settings now and as created (``initial``,
    None while no life record changed them), whether its unit was removed, and its life records
    (:func:`app.services.life_records.public`), oldest first."""

    unit_id: str | None
    n_particles: int
    disturbance_scale: float
    unit_removed: bool
    initial: dict[str, Any] | None
    records: list[dict[str, Any]]

    @property
    def life(self) -> int:
        return 1 + sum(1 for r in self.records if r["kind"] == "renewal")

    @property
    def since(self) -> float:
        """Where the current life started (the last renewal's cycles; 0 for the first life)."""
        return max((float(r["cycles"]) for r in self.records if r["kind"] == "renewal"), default=0.0)


def _scale(v: float | None) -> str:
    return "–" if v is None else f"{float(v):.3g}"


def life_mark(r: dict[str, Any]) -> dict[str, Any]:
    """A life record as a mark on the crack chart's cycle axis: a short ``label`` ("repair → life 2",
    "reconfigured 2,000 → 3,100 particles") and the whole record in words (``tip``)."""
    cycles = float(r["cycles"])
    if r["kind"] == "renewal":
        kind = r.get("renewal") or "renewal"
        crack = r.get("crack_m") or {}
        label = f"{kind} → life {int(r['life'])}"
        tip = (f"{kind} at {cycles_text(cycles)} cycles: life {int(r['life'])} starts"
               + (f" from a crack of {float(crack['mean']) * 1000:.3f} ± {float(crack.get('sd') or 0) * 1000:.3f} mm"
                  if "mean" in crack else ""))
        if r.get("note"):
            tip += f" ({r['note']})"
    else:
        n, ds = r.get("n_particles") or {}, r.get("disturbance_scale") or {}
        moves = []
        if n.get("before") != n.get("after"):
            moves.append(f"{_count(n.get('before'))} → {_count(n.get('after'))} particles")
        if ds.get("before") != ds.get("after"):
            moves.append(f"disturbance scale {_scale(ds.get('before'))} → {_scale(ds.get('after'))}")
        label = "reconfigured " + (moves[0] if moves else "(no change)")
        cause = (f"system revision {r['revision']}" if r.get("cause") == "revision"
                 else f"rebound to unit {r['unit_id']}" if r.get("cause") == "rebinding" and r.get("unit_id")
                 else "unbound from its unit" if r.get("cause") == "rebinding" else "reconfiguration")
        tip = f"reconfigured at {cycles_text(cycles)} cycles by {cause}: " + (", ".join(moves) or "no change")
    return {"record_id": int(r["record_id"]), "kind": r["kind"], "cycles": cycles, "life": int(r["life"]),
            "label": label, "tip": tip}


def _count(v: float | None) -> str:
    return "–" if v is None else f"{int(round(float(v))):,}"


def lives_block(cid: str, lives: ComponentLives) -> str:
    """A component's lives on the asset page (docs/ui.md): its life now and where it started, a
    ``unit removed`` badge, its particle count as created and now (once a reconfiguration changed
    it), and its renewals and reconfigurations, as a table (the text alternative of the crack
    chart's marks) and as data for those marks (``data-life-marks``)."""
    c = escape(cid)
    since = "since creation" if lives.life == 1 else f"since {cycles_text(lives.since)} cycles"
    removed = (' <span class="badge warn" data-slot="unit-removed">unit removed</span> <span class="muted">a '
               f"revision of the system removed unit {escape(lives.unit_id or '–')}; the component keeps its last "
               "settings</span>" if lives.unit_removed else "")
    settings = []
    initial = lives.initial or {}
    if initial.get("n_particles") is not None and int(initial["n_particles"]) != lives.n_particles:
        settings.append(f"particles {_count(initial['n_particles'])} at creation → {lives.n_particles:,} now")
    elif initial:
        settings.append(f"particles {lives.n_particles:,} (as created)")
    if initial.get("disturbance_scale") is not None and float(initial["disturbance_scale"]) != lives.disturbance_scale:
        settings.append(f"disturbance scale {_scale(initial['disturbance_scale'])} → {_scale(lives.disturbance_scale)}")
    if initial and initial.get("unit_id") != lives.unit_id:
        settings.append(f"unit {escape(initial.get('unit_id') or 'none')} → {escape(lives.unit_id or 'none')}")
    particles = (f'<span data-slot="particles" data-initial="{int(initial["n_particles"])}" '
                 f'data-now="{lives.n_particles}"> · {escape("; ".join(settings))}</span>'
                 if initial.get("n_particles") is not None else '<span data-slot="particles"></span>')
    marks = [life_mark(r) for r in lives.records]
    rows = "".join(
        f'<tr data-life-record="{m["record_id"]}" data-kind="{escape(m["kind"])}">'
        f'<td class="num">{cycles_text(m["cycles"])}</td><td>{escape(m["label"])}</td>'
        f'<td class="num">{m["life"]}</td><td>{escape(m["tip"])}</td></tr>'
        for m in marks)
    table = (
        f'<details data-slot="life-records" data-records="{len(marks)}"><summary>Renewals and reconfigurations '
        f'({len(marks)}, marked on the crack chart)</summary><table data-table="life-records"><thead><tr>'
        '<th class="num" scope="col">at (cycles)</th><th scope="col">mark</th><th class="num" scope="col">life</th>'
        f'<th scope="col">what happened</th></tr></thead><tbody>{rows}</tbody></table></details>'
        if marks else '<div data-slot="life-records" data-records="0"></div>')
    return (
        f'<div class="lives" data-lives="{c}" data-life="{lives.life}" data-life-since="{lives.since!r}">'
        f'<p data-slot="life"><strong>life {lives.life}</strong>, {escape(since)}{removed}</p>'
        f"{particles}{table}{json_data('data-life-marks', cid, marks)}</div>"
    )
