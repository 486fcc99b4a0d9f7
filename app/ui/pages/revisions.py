"""A system's revisions on its page (SPEC §8.1): the picker, the change marks and what changed."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from html import escape
from typing import Any
from urllib.parse import quote

from app.ui.fram_svg import CHANGE_TAGS
from app.ui.pages.system_index import TABLE_MAX_ROWS

#: where the revision picker goes in a system page's content (rendered per request: the list of
#: revisions grows, the content of one revision does not)
REVISIONS_SLOT = "<!--revision-picker-->"
#: revisions the picker lists at most (the latest ones, and the one shown)
LISTED_REVISIONS = 100
FIRST_REVISION_SUMMARY = "initial revision"


@dataclass(frozen=True)
class RevisionEntry:
    """One revision as the picker lists it."""

    revision: int
    created_at: datetime | None
    summary: str | None


@dataclass(frozen=True)
class Shown:
    """The revision a system page shows: its number, the system's current one, what changed from
    the previous revision (None for the first) and what the next one changes (None for the last)."""

    revision: int
    current: int
    changes: dict[str, Any] | None = None
    next_changes: dict[str, Any] | None = None

    @property
    def query(self) -> int | None:
        """The ``?revision=`` an API link of this page names (None for the current revision)."""
        return None if self.revision == self.current else self.revision


def _when(at: datetime | None) -> str:
    return at.strftime("%Y-%m-%d %H:%M UTC") if at is not None else "–"


def revision_picker(row_id: str, revisions: list[RevisionEntry], shown: int, current: int, total: int) -> str:
    """The picker: a form that GETs the system page with ``?revision=``, listing ``revisions``
    (newest first) with their dates and summaries; it works without a script."""
    sid = quote(row_id, safe="")
    options = []
    for r in revisions:
        summary = r.summary or FIRST_REVISION_SUMMARY
        tail = " (current)" if r.revision == current else ""
        selected = " selected" if r.revision == shown else ""
        options.append(f'<option value="{r.revision}"{selected} data-summary="{escape(summary)}">'
                       f"{r.revision} · {escape(_when(r.created_at))} · {escape(summary)}{tail}</option>")
    capped = (f' <span class="muted" data-slot="revisions-capped">{len(revisions):,} of {total:,} revisions listed '
              "(the latest and the one shown); <code>GET /v1/systems/{id}/revisions</code> lists them all</span>"
              if len(revisions) < total else "")
    return (
        f'<form class="toolbar revisions" id="revision-picker" method="get" action="/ui/systems/{escape(sid)}">'
        '<label for="revision">Revision</label>'
        f'<select id="revision" name="revision" aria-describedby="revision-shown">{"".join(options)}</select>'
        '<button type="submit">Show</button>'
        f'<span class="status" id="revision-shown">showing revision {shown} of {current}'
        f'{" (the current one)" if shown == current else ""}</span>{capped}</form>'
    )


def with_picker(content: str, picker: str) -> str:
    """A system page's content with its revision picker in place."""
    return content.replace(REVISIONS_SLOT, picker, 1)


def change_marks(shown: Shown) -> tuple[dict[str, list[str]], dict[tuple[str, str], list[str]], dict[str, str]]:
    """The marks of the shown revision's drawing and table: units and couplings added or edited since
    the previous revision, and those the next revision removes; and each mark in words."""
    units: dict[str, list[str]] = {}
    couplings: dict[tuple[str, str], list[str]] = {}
    if shown.changes is not None:
        for uid in shown.changes["units"]["added"]:
            units.setdefault(uid, []).append("added")
        for uid in shown.changes["units"]["edited"]:
            units.setdefault(uid, []).append("edited")
        for e in shown.changes["couplings"]["added"]:
            couplings.setdefault((e["source"], e["target"]), []).append("added")
        for e in shown.changes["couplings"].get("changed", []):
            couplings.setdefault((e["source"], e["target"]), []).append("edited")
    if shown.next_changes is not None:
        for uid in shown.next_changes["units"]["removed"]:
            units.setdefault(uid, []).append("removed-next")
        for e in shown.next_changes["couplings"]["removed"]:
            couplings.setdefault((e["source"], e["target"]), []).append("removed-next")
    r = shown.revision
    notes = {"added": f"added in revision {r}", "edited": f"edited in revision {r}",
             "removed-next": f"removed in revision {r + 1}"}
    return units, couplings, notes


def change_legend(used: set[str], shown: Shown) -> str:
    """What each change mark means, in words; only the marks the page uses."""
    r = shown.revision
    meaning = {
        "added": (f"added in revision {r}", "a green outline; a coupling drawn green with a halo"),
        "edited": (f"edited in revision {r} (its definition changed)", "a purple outline; a coupling with a halo"),
        "removed-next": (f"removed in revision {r + 1} (still part of this one)",
                         "a dashed red outline; a coupling drawn dashed red"),
    }
    items = "".join(
        f'<li data-change="{m}"><span class="swatch" data-change="{m}" aria-hidden="true"></span>'
        f'<span class="change-tag" data-change="{m}">{escape(CHANGE_TAGS[m][0])} {escape(CHANGE_TAGS[m][1])}</span> '
        f"{escape(meaning[m][0])} <span class=\"muted\">({escape(meaning[m][1])})</span></li>"
        for m in ("added", "edited", "removed-next") if m in used)
    if not items:
        return ""
    return f'<ul class="change-legend" id="change-legend" aria-label="What the change marks mean">{items}</ul>'


def _edge_cells(e: dict[str, Any]) -> str:
    return (f'<td>{escape(e["source"])} → {escape(e["target"])}</td>'
            f'<td>{escape(", ".join(e.get("labels") or []) or "added by hand")}</td>'
            f'<td>{escape(", ".join(e.get("aspects") or []) or "input")}</td>'
            f'<td class="num">{float(e.get("weight", 1.0)):g}</td>')


def _couplings_changed(changes: dict[str, Any], revision: int) -> str:
    """The couplings added, changed and removed since the previous revision (removed ones are not in
    the drawing, so this table is the only place that shows them)."""
    c = changes["couplings"]
    rows = ([f'<tr data-coupling-change="removed"><td>removed</td>{_edge_cells(e)}</tr>' for e in c["removed"]]
            + [f'<tr data-coupling-change="added"><td>added</td>{_edge_cells(e)}</tr>' for e in c["added"]]
            + [f'<tr data-coupling-change="changed"><td>changed</td>{_edge_cells(e["after"])}</tr>'
               for e in c.get("changed", [])])
    if not rows:
        return f'<p class="muted" id="couplings-unchanged">No coupling changed from revision {revision - 1}.</p>'
    return (
        f'<h3 id="couplings-changed-heading">Couplings changed from revision {revision - 1}</h3>'
        '<div class="scroll"><table class="data" id="couplings-changed" aria-labelledby="couplings-changed-heading">'
        '<thead><tr><th scope="col">change</th><th scope="col">coupling</th><th scope="col">shared labels</th>'
        '<th scope="col">aspects entered</th><th class="num" scope="col">weight z</th></tr></thead>'
        f'<tbody>{"".join(rows)}</tbody></table></div>'
    )


def _cl(v: float | None) -> str:
    return "–" if v is None else f"{float(v):.4f}"


_NOT_HERE = '<span class="muted">not in this revision</span>'


def _coupling_loss_changed(changes: dict[str, Any], names: dict[str, str], revision: int) -> str:
    """Per unit whose status or coupling loss changed: CL before → after (SPEC §2.3); the others are
    counted. At most :data:`TABLE_MAX_ROWS` rows, the largest changes first past that."""
    moved = [u for u in changes["per_unit"] if u["status"] != "unchanged" or "coupling_loss" in u["changed"]]
    kept = len(changes["per_unit"]) - len(moved)
    if len(moved) > TABLE_MAX_ROWS:
        def size(u: dict[str, Any]) -> float:
            b, a = u["coupling_loss"]["before"], u["coupling_loss"]["after"]
            return float("inf") if a is None or b is None else abs(float(a) - float(b))
        moved = sorted(moved, key=lambda u: -size(u))[:TABLE_MAX_ROWS]
    status_words = {"added": "+ added", "removed": "− removed", "edited": "~ edited", "unchanged": "–"}
    rows = []
    for u in moved:
        b, a = u["coupling_loss"]["before"], u["coupling_loss"]["after"]
        delta = "–" if a is None or b is None else f"{float(a) - float(b):+.4f}"
        rows.append(
            f'<tr data-unit-change="{escape(u["id"])}" data-status="{escape(u["status"])}">'
            f'<td>{escape(u["id"])}</td><td>{escape(names[u["id"]]) if u["id"] in names else _NOT_HERE}</td>'
            f'<td>{escape(status_words.get(u["status"], u["status"]))}</td>'
            f'<td class="num">{_cl(b)}</td><td class="num">{_cl(a)}</td><td class="num">{delta}</td></tr>')
    keep = "s keep their" if kept != 1 else " keeps its"
    note = f'<p class="muted">{kept:,} other unit{keep} coupling loss.</p>' if kept else ""
    if not rows:
        return '<p class="muted" id="coupling-loss-unchanged">No unit\'s coupling loss changed.</p>'
    return (
        f'<h3 id="coupling-loss-changed-heading">Coupling loss CL, revision {revision - 1} → {revision}</h3>'
        '<div class="scroll"><table class="data" id="coupling-loss-changed" '
        'aria-labelledby="coupling-loss-changed-heading"><thead><tr><th scope="col">unit</th><th scope="col">name</th>'
        f'<th scope="col">change</th><th class="num" scope="col">CL in {revision - 1}</th>'
        f'<th class="num" scope="col">CL in {revision}</th><th class="num" scope="col">difference</th></tr></thead>'
        f'<tbody>{"".join(rows)}</tbody></table></div>{note}'
    )


def what_changed(shown: Shown, names: dict[str, str]) -> str:
    """What changed from the previous revision: a line, the couplings and the coupling losses."""
    if shown.changes is None:
        return ""
    ch, r = shown.changes, shown.revision
    removed = ch["units"]["removed"]
    gone = f' Removed: {escape(", ".join(removed))}.' if removed else ""
    return (
        '<section class="card changes" id="revision-changes" aria-labelledby="revision-changes-heading">'
        f'<h2 id="revision-changes-heading">What changed from revision {r - 1}</h2>'
        f'<p data-slot="revision-summary">{escape(ch.get("summary", ""))}.{gone}</p>'
        + _couplings_changed(ch, r) + _coupling_loss_changed(ch, names, r) + "</section>"
    )
