"""A layered, left-to-right layout of a FRAM coupling network (computed server-side).

Outputs flow to the right, as in the FRAM Model Visualiser: a unit is placed in a column
after the units that feed it. The method is Sugiyama's framework, kept small:

1. **Cycles.** Feedback loops are normal in FRAM. A linear order of the units with few
   edges going backwards is found by a greedy heuristic (Eades, Lin & Smyth 1993) and by
   sifting, starting both from that order and from the definition order (the order an
   engineer wrote the units in); the order with fewer backward edges wins, the
   definition order on a tie. Backward edges are reversed for the layering only.
2. **Columns.** Longest-path layering; sources are then pulled right, next to what they
   feed. A column holds at most ``max_per_layer`` units (about 1.3·√n): extra units move
   on to the next column and the constraints are propagated again.
3. **Dummies.** A forward edge spanning several columns gets a waypoint in every column
   it crosses within its band. Waypoints take part in the ordering and the spacing, so
   curves run in the gaps between hexagons instead of behind them. An edge into a later
   band is drawn as one curve from band to band; it keeps waypoints in the columns of its
   own two bands only, so no edge has more than ``2·(max_layers_per_band − 1)`` and the
   layout grows with the couplings, not with couplings × columns. An edge going backwards
   within a lane runs back in a channel of its own just above its row (``top_channel``: it
   enters a T or C corner) or below it; the lane is padded to hold its channels.
4. **Order.** Barycentre sweeps (down and up, a few rounds) order each column to reduce
   crossings; the first order is the definition order, so the result is deterministic.
5. **Heights.** Each item moves towards the mean height of its neighbours in the next
   column, alternately left and right; within a column the order is kept and items are
   pushed apart to at least their pitch (a hexagon's height plus a gap; less for a
   waypoint) by an isotonic fit, so hexagons never overlap, whatever the graph.
6. **Lanes.** When the units name two or more subsystems, each subsystem gets a
   horizontal lane (in the order the definition first names them): the columns are
   shared, the heights are computed lane by lane, and lanes are stacked without
   overlapping. An edge from lane to lane has no waypoints (a direct curve), so the
   lanes stay compact.
7. **Bands.** More than ``max_layers_per_band`` columns (a long chain) are folded into
   bands stacked top to bottom, so the drawing stays readable at 1280 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import pairwise

import networkx as nx


@dataclass(frozen=True)
class Placement:
    layer: int
    band: int
    column: int
    x: float
    y: float


@dataclass
class Layout:
    nodes: dict[str, Placement]
    #: waypoints of each edge between its ends, in drawing order (source to target)
    waypoints: dict[tuple[str, str], list[tuple[float, float]]] = field(default_factory=dict)
    #: edges that go against the flow (from a later column to an earlier or the same one)
    backward: set[tuple[str, str]] = field(default_factory=set)
    #: (lane label, top, bottom) of every lane drawn, in layout coordinates
    lanes: list[tuple[str, float, float]] = field(default_factory=list)
    #: height of the horizontal channel a backward edge runs back in, above or below its row
    channels: dict[tuple[str, str], float] = field(default_factory=dict)


def _back_count(order: list[str], edges: list[tuple[str, str]]) -> int:
    pos = {n: i for i, n in enumerate(order)}
    return sum(1 for u, v in edges if pos[u] > pos[v])


def _eades(g: nx.DiGraph, index: dict[str, int]) -> list[str]:
    h = nx.DiGraph()
    h.add_nodes_from(g.nodes)
    h.add_edges_from((u, v) for u, v in g.edges if u != v)
    left: list[str] = []
    right: list[str] = []
    while h.number_of_nodes():
        changed = True
        while changed:
            changed = False
            for n in sorted((n for n in h.nodes if h.out_degree(n) == 0), key=index.__getitem__):
                right.append(n)
                h.remove_node(n)
                changed = True
            for n in sorted((n for n in h.nodes if h.in_degree(n) == 0), key=index.__getitem__):
                left.append(n)
                h.remove_node(n)
                changed = True
        if h.number_of_nodes():
            best = max(h.nodes, key=lambda n: (h.out_degree(n) - h.in_degree(n), -index[n]))
            left.append(best)
            h.remove_node(best)
    return left + right[::-1]


def _sift(order: list[str], g: nx.DiGraph, rounds: int = 4) -> list[str]:
    """Move each unit to the place in the order where it has the fewest backward edges."""
    order = list(order)
    for _ in range(rounds):
        improved = False
        for n in list(order):
            rest = [m for m in order if m != n]
            preds, succs = set(g.predecessors(n)), set(g.successors(n))
            # cost at insertion point k: successors before it + predecessors after it
            cost = sum(1 for m in rest if m in preds)  # k = 0: every predecessor is after
            best_k, best = 0, cost
            current = order.index(n)
            costs = [cost]
            for k, m in enumerate(rest, start=1):
                cost += (1 if m in succs else 0) - (1 if m in preds else 0)
                costs.append(cost)
                if cost < best:
                    best_k, best = k, cost
            if costs[current] > best:
                order = rest[:best_k] + [n] + rest[best_k:]
                improved = True
        if not improved:
            break
    return order


def linear_order(g: nx.DiGraph) -> list[str]:
    """A linear order with few backward edges (see the module's step 1)."""
    index = {n: i for i, n in enumerate(g.nodes)}
    edges = [(u, v) for u, v in g.edges if u != v]
    candidates = [_sift(list(g.nodes), g), _sift(_eades(g, index), g)]
    return min(candidates, key=lambda o: _back_count(o, edges))


def feedback_edges(g: nx.DiGraph) -> set[tuple[str, str]]:
    order = linear_order(g)
    pos = {n: i for i, n in enumerate(order)}
    return {(u, v) for u, v in g.edges if u != v and pos[u] > pos[v]}


def _layers(g: nx.DiGraph, back: set[tuple[str, str]], max_per_layer: int) -> dict[str, int]:
    dag = nx.DiGraph()
    dag.add_nodes_from(g.nodes)
    for u, v in g.edges:
        if u != v:
            dag.add_edge(*((v, u) if (u, v) in back else (u, v)))
    index = {n: i for i, n in enumerate(g.nodes)}
    topo = list(nx.lexicographical_topological_sort(dag, key=index.__getitem__))
    layer = {n: 0 for n in topo}
    for n in topo:
        for s in dag.successors(n):
            layer[s] = max(layer[s], layer[n] + 1)
    for n in reversed(topo):  # pull sources right, next to what they feed
        succ = list(dag.successors(n))
        if succ and dag.in_degree(n) == 0:
            layer[n] = min(layer[s] for s in succ) - 1
    changed = True
    while changed:  # width bound: an overfull column spills into the next one
        changed = False
        by_layer: dict[int, list[str]] = {}
        for n in topo:
            by_layer.setdefault(layer[n], []).append(n)
        for lv in sorted(by_layer):
            members = by_layer[lv]
            if len(members) > max_per_layer:
                members.sort(key=lambda n: (-dag.in_degree(n), index[n]))
                for n in members[max_per_layer:]:
                    layer[n] = lv + 1
                changed = True
                break
        if changed:
            for n in topo:
                for s in dag.successors(n):
                    if layer[s] <= layer[n]:
                        layer[s] = layer[n] + 1
    low = min(layer.values(), default=0)
    return {n: layer[n] - low for n in g.nodes}


def _separate(ideal: list[float], gaps: list[float]) -> list[float]:
    """Positions in the given order, as close to ``ideal`` as possible (least squares), with
    item ``i+1`` at least ``gaps[i]`` below item ``i``: pool-adjacent-violators on the
    ideal heights less the cumulative gaps."""
    offsets = [0.0]
    for gap in gaps:
        offsets.append(offsets[-1] + gap)
    shifted = [v - o for v, o in zip(ideal, offsets, strict=True)]
    blocks: list[list[float]] = []  # [sum, count]
    for v in shifted:
        blocks.append([v, 1.0])
        while len(blocks) > 1 and blocks[-2][0] / blocks[-2][1] > blocks[-1][0] / blocks[-1][1]:
            s, c = blocks.pop()
            blocks[-1][0] += s
            blocks[-1][1] += c
    fitted: list[float] = []
    for s, c in blocks:
        fitted.extend([s / c] * int(c))
    return [v + o for v, o in zip(fitted, offsets, strict=True)]


def _group_by_lane(items: list[object], lane_of: dict[object, int]) -> dict[int, list[object]]:
    """``items`` split by lane, each part in the order given (one pass, however many lanes)."""
    parts: dict[int, list[object]] = {}
    for it in items:
        parts.setdefault(lane_of[it], []).append(it)
    return parts


def _span(lu: int, lv: int, per_band: int) -> range | list[int]:
    """Columns a forward edge from column ``lu`` to ``lv`` holds a waypoint in: every column
    between them in one band; for an edge into a later band (drawn as one curve from band to
    band), only the columns of its own two bands, so it holds at most ``2·(per_band − 1)``."""
    if lu // per_band == lv // per_band:
        return range(lu + 1, lv)
    end_of_first = (lu // per_band + 1) * per_band
    start_of_last = (lv // per_band) * per_band
    return [*range(lu + 1, end_of_first), *range(start_of_last, lv)]


def layered_layout(g: nx.DiGraph, *, dx: float, dy: float, dummy_pitch: float = 20.0,
                   max_per_layer: int | None = None, max_layers_per_band: int = 7,
                   lanes: dict[str, str | None] | None = None, lane_gap: float = 0.0,
                   node_height: float | None = None,
                   top_channel: set[tuple[str, str]] | None = None, channel_pitch: float = 8.0) -> Layout:
    """Centres of the units (columns ``dx`` apart, hexagons at least ``dy`` apart) and the
    waypoints of every edge.

    Past the linear order (step 1, quadratic in the units), each step is linear in the units
    and waypoints, and an edge has at most ``2·(max_layers_per_band − 1)`` waypoints, so the
    work grows with the units and couplings, not with couplings × columns.
    """
    n = g.number_of_nodes()
    if n == 0:
        return Layout(nodes={})
    width_bound = max_per_layer or max(3, math.ceil(1.3 * math.sqrt(n)))
    back = feedback_edges(g)
    layer = _layers(g, back, width_bound)
    n_layers = max(layer.values()) + 1
    top_channel = top_channel or set()

    lane_index: dict[str, int] = {}
    for node in g.nodes:
        lane_index.setdefault((lanes or {}).get(node) or "", len(lane_index))
    lane_names = list(lane_index)
    use_lanes = len(lane_names) > 1
    lane_of: dict[object, int] = {
        node: lane_index[(lanes or {}).get(node) or ""] if use_lanes else 0 for node in g.nodes}
    # items per column: units, then edge waypoints (dummies)
    item_layer: dict[object, int] = {node: li for node, li in layer.items()}
    chains: dict[tuple[str, str], list[tuple[str, str, int]]] = {}
    links: list[tuple[object, object]] = []
    for u, v in g.edges:
        if u == v:
            continue
        lu, lv = layer[u], layer[v]
        # from lane to lane, a direct curve (so lanes stay compact); backward, a channel
        span = _span(lu, lv, max_layers_per_band) if lane_of[u] == lane_of[v] and lv > lu else []
        chain = [(u, v, k) for k in range(len(span))]
        for d, lvl in zip(chain, span, strict=True):
            item_layer[d] = lvl
            lane_of[d] = lane_of[u]
        seq: list[object] = [u, *chain, v]
        links.extend(pairwise(seq))
        chains[(u, v)] = chain

    rows: list[list[object]] = [[] for _ in range(n_layers)]
    for item in list(g.nodes) + [d for c in chains.values() for d in c]:
        rows[item_layer[item]].append(item)
    nbrs: dict[object, list[object]] = {item: [] for item in item_layer}
    for a, b in links:
        nbrs[a].append(b)
        nbrs[b].append(a)

    pos = {it: i for row in rows for i, it in enumerate(row)}

    def sweep(indices: range, towards: int) -> None:
        for li in indices:
            keyed = []
            for i, it in enumerate(rows[li]):
                ref: list[float] = [pos[m] for m in nbrs[it] if (item_layer[m] - li) * towards > 0]
                keyed.append((sum(ref) / len(ref) if ref else float(i), i, it))
            rows[li] = [it for _, _, it in sorted(keyed, key=lambda t: (lane_of[t[2]], t[0], t[1]))]
            for i, it in enumerate(rows[li]):
                pos[it] = i

    for _ in range(6):
        sweep(range(1, n_layers), -1)
        sweep(range(n_layers - 2, -1, -1), 1)

    def pitch(it: object) -> float:
        return dy if isinstance(it, str) else dummy_pitch

    y: dict[object, float] = {}
    for row in rows:
        for part in _group_by_lane(row, lane_of).values():
            acc = 0.0
            for i, it in enumerate(part):
                if i:
                    acc += (pitch(part[i - 1]) + pitch(it)) / 2
                y[it] = acc
            for it in part:
                y[it] -= acc / 2

    def band_of(li: int) -> int:
        return li // max_layers_per_band

    def relax(indices: range, towards: int) -> None:
        for li in indices:
            for lane, row in _group_by_lane(rows[li], lane_of).items():
                ideal = []
                for it in row:
                    ref = [y[m] for m in nbrs[it]
                           if (item_layer[m] - li) * towards > 0 and band_of(item_layer[m]) == band_of(li)
                           and lane_of[m] == lane]
                    ideal.append(0.5 * y[it] + 0.5 * sum(ref) / len(ref) if ref else y[it])
                gaps = [(pitch(a) + pitch(b)) / 2 for a, b in pairwise(row)]
                for it, value in zip(row, _separate(ideal, gaps), strict=True):
                    y[it] = value

    for _ in range(8):
        relax(range(1, n_layers), -1)
        relax(range(n_layers - 2, -1, -1), 1)

    # backward edges inside one lane and band run back in channels above or below it
    loops_in: dict[tuple[int, int], list[tuple[str, str]]] = {}
    for u, v in chains:
        if layer[v] < layer[u] and lane_of[u] == lane_of[v] and band_of(layer[u]) == band_of(layer[v]):
            loops_in.setdefault((band_of(layer[u]), lane_of[u]), []).append((u, v))

    n_bands = band_of(n_layers - 1) + 1
    xy: dict[object, tuple[float, float]] = {}
    nodes: dict[str, Placement] = {}
    boxes: list[tuple[str, float, float]] = []
    channels: dict[tuple[str, str], float] = {}
    half_node = (node_height if node_height is not None else 0.7 * dy) / 2
    offset = 0.0
    for band in range(n_bands):
        in_band = [it for li in range(band * max_layers_per_band, min(n_layers, (band + 1) * max_layers_per_band))
                   for it in rows[li]]
        by_lane = _group_by_lane(in_band, lane_of)
        for lane in range(len(lane_names) if use_lanes else 1):
            items = by_lane.get(lane)
            if not items:
                continue
            loops = sorted(loops_in.get((band, lane), []), key=lambda e: (layer[e[0]] - layer[e[1]], e))
            ups = [e for e in loops if e in top_channel]
            downs = [e for e in loops if e not in top_channel]
            pad = max(0.0, 10.0 + channel_pitch * len(ups) - (dy - half_node * 2) / 2)
            pad_down = max(0.0, 10.0 + channel_pitch * len(downs) - (dy - half_node * 2) / 2)
            top = min(y[it] - pitch(it) / 2 for it in items) - pad
            bottom = max(y[it] + pitch(it) / 2 for it in items) + pad_down
            if use_lanes:
                offset += lane_gap
                boxes.append((lane_names[lane] or "other", offset - lane_gap, offset + bottom - top))
            for it in items:
                col = item_layer[it] - band * max_layers_per_band
                xy[it] = (col * dx, offset + y[it] - top)
                if isinstance(it, str):
                    nodes[it] = Placement(layer=layer[it], band=band, column=col, x=xy[it][0], y=xy[it][1])
            units_here = [xy[it][1] for it in items if isinstance(it, str)]
            for k, e in enumerate(ups):
                channels[e] = min(units_here) - half_node - 10.0 - channel_pitch * k
            for k, e in enumerate(downs):
                channels[e] = max(units_here) + half_node + 10.0 + channel_pitch * k
            offset += bottom - top + (0.25 * dy if use_lanes else 0.5 * dy)
    waypoints: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for (u, v), chain in chains.items():
        same_band = band_of(layer[u]) == band_of(layer[v])
        waypoints[(u, v)] = [xy[d] for d in chain] if same_band else []
    backward = {(u, v) for (u, v) in chains if layer[v] <= layer[u]}
    return Layout(nodes={m: nodes[m] for m in g.nodes}, waypoints=waypoints, backward=backward, lanes=boxes,
                  channels=channels)
