"""Engine speed (issue §1): update time per method at N = 1,000 / 10,000 / 100,000, RUL time in
quadrature and stochastic mode, and the snapshot size per asset.

Data: an An–Choi–Kim path measured every 50 cycles up to 2,000 cycles (40 updates); the first
5 updates of each run are warm-up and not timed (the prior cloud is widest there).  Times are
wall-clock ``perf_counter`` of ``Estimator.update`` alone; the five methods take turns run by run
on the same data, so their ratios depend little on the machine's phase.
"""

from __future__ import annotations

from functools import partial

from app.estimation import Estimator
from bench.common import (
    METHODS,
    Section,
    fmt,
    ms_stats,
    new_component,
    normals_probe,
    plate_model,
    pyplot,
    savefig,
    simulate_path,
    table,
    timed,
)

SIZES = (1000, 10_000, 100_000)
WARMUP = 5


def _runs(n: int, quick: bool) -> int:
    if quick:
        return 1
    return {1000: 4, 10_000: 3}.get(n, 2)


def time_methods(n: int, runs: int, stop: float) -> dict[str, dict]:
    """Update times (after warm-up), RUL times and the snapshot size of every method at one N.

    The methods take turns run by run (run r of every method, then run r + 1), so a slower phase of
    the shared machine falls on all of them alike and the ratios stay fair; within a run one
    method has the machine to itself, as a service worker has for one asset's update.
    """
    acc = {m: {"updates": [], "quad": [], "stoch": [], "write": [], "read": [], "size": 0, "detached": 0}
           for m in METHODS}
    for r in range(runs):
        path = simulate_path(r, 0.001, step=50.0, stop=stop)
        for m in METHODS:
            model = plate_model()
            est = Estimator.create(model, new_component(model, {"method": m}), n_particles=n, seed=r)
            for k, (c, y) in enumerate(zip(path.cycles, path.measured, strict=True)):
                dt = timed(partial(est.update, float(c), float(y)))
                if k >= WARMUP:
                    acc[m]["updates"].append(dt)
            a = acc[m]
            a["quad"] += [timed(est.rul) for _ in range(5)]
            a["stoch"] += [timed(partial(est.rul, mode="stochastic")) for _ in range(1 if n >= 100_000 else 2)]
            blob = est.to_bytes()
            a["size"] = len(blob)
            a["detached"] = len(est.to_bytes(detach_parameters=True))
            a["write"] += [timed(est.to_bytes) for _ in range(5)]
            a["read"] += [timed(partial(Estimator.from_bytes, blob)) for _ in range(5)]
    out = {}
    for m, a in acc.items():
        upd = ms_stats(a["updates"]) | {"mean": 1e3 * sum(a["updates"]) / len(a["updates"])}
        out[m] = {"update": upd, "quad": ms_stats(a["quad"]), "stoch": ms_stats(a["stoch"]), "bytes": a["size"],
                  "detached": a["detached"], "write": ms_stats(a["write"]), "read": ms_stats(a["read"])}
    return out


#: Repetitions of the N = 10,000 measurement (the speed targets are stated at that N).
REPEATS_AT_TARGET = 5


def run(quick: bool) -> Section:
    stop = 1000.0 if quick else 2000.0
    res = {}
    repeats: list[dict[str, dict]] = []
    for n in SIZES:
        reps = []
        for _ in range(REPEATS_AT_TARGET if n == 10_000 and not quick else 1):
            probe = normals_probe()
            reps.append(time_methods(n, _runs(n, quick), stop) | {"probe": probe})
        if n == 10_000:
            repeats = reps
        # the middle repetition by `pf` median (the only one when there is one)
        middle = sorted(reps, key=lambda rep: rep["pf"]["update"]["median"])[len(reps) // 2]
        for m in METHODS:
            res[m, n] = middle[m]
    upd_rows = [[m] + [v for n in SIZES for v in (res[m, n]["update"]["median"], res[m, n]["update"]["mean"],
                                                 res[m, n]["update"]["p90"])] for m in METHODS]
    ratio_rows = [[m] + [f"{res[m, n]['update'][stat] / res['pf', n]['update'][stat]:.2f}"
                         for n in SIZES for stat in ("median", "mean")] for m in METHODS if m != "pf"]
    rul_rows = [[m] + [v for n in SIZES for v in (res[m, n]["quad"]["median"], res[m, n]["stoch"]["median"])]
                for m in METHODS]
    size_rows = [[m] + [v for n in SIZES for v in (f"{res[m, n]['bytes']:,}", f"{res[m, n]['detached']:,}",
                                                  res[m, n]["write"]["median"], res[m, n]["read"]["median"])]
                 for m in METHODS]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for m in METHODS:
        ax.loglog(SIZES, [res[m, n]["update"]["median"] for n in SIZES], "o-", label=m)
    ax.set(xlabel="particles N", ylabel="median update time (ms)", title="Engine update time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    link = savefig(fig, "engine_update_time.png")
    n_upd = res[METHODS[0], SIZES[0]]["update"]["n"]
    pf_medians = " / ".join(fmt(rep["pf"]["update"]["median"]) for rep in repeats)
    ca_medians = " / ".join(fmt(rep["coupling_aware"]["update"]["median"]) for rep in repeats)
    probes = " / ".join(f"{rep['probe']:.0f}" for rep in repeats)
    body = "\n\n".join([
        f"An–Choi–Kim path, a measurement every 50 cycles up to {stop:.0f} cycles; updates after the first "
        f"{WARMUP} are timed ({n_upd} timed updates per method at N = 1,000; runs per N: "
        + ", ".join(f"{n:,}: {_runs(n, quick)}" for n in SIZES) + ").",
        "**Update time** (ms per `Estimator.update`; the methods take turns run by run on the same data):",
        table(["method"] + [h for n in SIZES for h in (f"N={n:,} median", "mean", "p90")], upd_rows),
        f"N = 10,000 was measured {len(repeats)} time(s), one after another: median `pf` update "
        f"{pf_medians} ms, `coupling_aware` {ca_medians} ms (drawing 20,000 standard normals took {probes} µs "
        "just before each); the tables "
        "show the middle repetition by `pf` median. This shared virtual machine has slower phases in which "
        "the same code runs up to twice as long.",
        "**Relative to `pf`** (the same statistic of `pf` at the same N):",
        table(["method"] + [h for n in SIZES for h in (f"N={n:,} median ×", "mean ×")], ratio_rows),
        "**RUL time** (ms per `Estimator.rul`, median; quadrature 5 calls, stochastic 1–2 calls with the "
        "default horizon, after the last update):",
        table(["method"] + [h for n in SIZES for h in (f"N={n:,} quadrature", "stochastic")], rul_rows),
        "**State size** (bytes of the whole snapshot `Estimator.to_bytes()`, and of the snapshot without the "
        "static parameters, `to_bytes(detach_parameters=True)`, which the service writes with every measurement; "
        "the parameters are written apart only when resampling changed them), and the "
        "median ms to write the whole snapshot (`to_bytes`) and read it back (`Estimator.from_bytes`), "
        "5 calls each per run:",
        table(["method"] + [h for n in SIZES for h in (f"N={n:,} bytes", "without parameters", "write", "read")],
              size_rows),
        link,
    ])
    summary = [f"engine N=10,000 repetitions: pf median {pf_medians} ms, coupling_aware median {ca_medians} ms, "
               f"normals probe {probes} µs"]
    summary += [f"engine update N={n:,} {m}: median {fmt(res[m, n]['update']['median'])} ms, "
               f"mean {fmt(res[m, n]['update']['mean'])} ms, p90 {fmt(res[m, n]['update']['p90'])} ms"
               for n in SIZES for m in ("pf", "coupling_aware")]
    summary += [f"engine rul N={n:,} pf: quadrature {fmt(res['pf', n]['quad']['median'])} ms, stochastic "
                f"{fmt(res['pf', n]['stoch']['median'])} ms; state {res['pf', n]['bytes']:,} B "
                f"({res['pf', n]['detached']:,} B without parameters), write "
                f"{fmt(res['pf', n]['write']['median'])} ms, read {fmt(res['pf', n]['read']['median'])} ms"
                for n in SIZES]
    head = [f"Engine update at N = 10,000: `pf` {fmt(res['pf', 10_000]['update']['median'])} ms, "
            f"`coupling_aware` {fmt(res['coupling_aware', 10_000]['update']['median'])} ms (median; "
            f"{res['coupling_aware', 10_000]['update']['median'] / res['pf', 10_000]['update']['median']:.1f} × `pf`); "
            f"quadrature RUL "
            f"{fmt(res['pf', 10_000]['quad']['median'])} ms; snapshot {res['pf', 10_000]['bytes'] / 1e3:.0f} kB."]
    return Section("Engine speed", body, summary, headline=head)
