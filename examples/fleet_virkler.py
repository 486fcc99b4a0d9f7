"""Fleet learning over HTTP on the Virkler panels: a fleet prior against independent constants.

Half of the 68 Virkler, Hillberry & Goel (1979) panels are posted as assets of one fleet, with
all their readings; the fleet's prior is fitted from those stored readings
(``POST /v1/fleets/{name}/prior``). Each of the other panels is then created twice, once
``from_fleet`` and once with independent normal constants (the members' secant-method fits,
their mean and sd: what a user would type without a fleet), both fed the same early readings.
The script prints, at the chosen fraction of life, the median |relative RUL error|, the 90 %
interval coverage and the median interval width relative to the true RUL of both.

Run it against a running service (``make run``) from the repository root::

    .venv/bin/python examples/fleet_virkler.py [--url http://127.0.0.1:8000] [--stage 0.25] [--data FILE]

The data are not in the repository. ``--data`` (default ``../shared/data/virkler/virkler.csv``)
is a CSV of ``specimen,cycles,crack_length_mm``, one row per panel and crack level, 68 × 164
rows. Public copies of Virkler's table: the R package ``hierRegSDE`` (``data/Virkler.rda``,
credited to E. J. Tuegel and B. M. Hillberry) and WAFO's ``wafo/wdemos/itmkurs/virkler.mat``;
either, written out in those three columns, will do.

The members are the odd-numbered panels (1, 3, 5, …) and the new assets the even-numbered
ones: Virkler's numbering is not exchangeable (panels 41–52 live about 10 % longer than
panels 1–24), so a fleet of the first panels tracked against the last ones would be a biased
split.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.client import ResonanceClient  # noqa: E402
from bench import datasets  # noqa: E402

#: Reading resolution of an optical crack measurement: σ_v of the independent baseline (m).
READING_SD_M = 1e-4
#: Particles of the members' own filters: their tracking is not what the fit uses.
MEMBER_PARTICLES = 200
#: Where the data come from, for a user who has not got them.
DATA_HINT = ("The Virkler, Hillberry & Goel (1979) panels are not shipped with Resonance: pass --data FILE, a CSV "
             "of specimen,cycles,crack_length_mm (public copies: the R package hierRegSDE, data/Virkler.rda; "
             "WAFO's wdemos/itmkurs/virkler.mat).")


@dataclass(frozen=True)
class Outcome:
    """One new asset's RUL at the stage against the truth."""

    prior: str
    panel: str
    relative_error: float
    covered: bool
    relative_width: float


def _component(model: dict, estimator: dict) -> dict:
    return {"id": "panel", "model": model, "estimator": estimator}


def independent_prior(members: Sequence[datasets.Specimen]) -> dict:
    """Independent normal (log10 C, m) from the members' secant fits: the no-fleet baseline."""
    fits = np.array([datasets.paris_fit(s, datasets.VIRKLER_MODEL) for s in members])
    return {"log10_c": {"mean": float(fits[:, 0].mean()), "sd": float(fits[:, 0].std(ddof=1))},
            "m": {"mean": float(fits[:, 1].mean()), "sd": float(fits[:, 1].std(ddof=1))}}


def post_members(client: ResonanceClient, fleet: str, members: Sequence[datasets.Specimen], prior: dict) -> int:
    """One asset per member, every reading posted; returns the readings posted."""
    posted = 0
    for i, s in enumerate(members):
        model = {**datasets.VIRKLER_MODEL, "measurement_noise_m": READING_SD_M,
                 "prior": {"crack_m": {"mean": float(s.crack_m[0]), "sd": READING_SD_M}, **prior}}
        asset = client.create_asset({"name": f"virkler-{s.name}", "fleet": fleet, "seed": i, "components": [
            _component(model, {"method": "pf", "n_particles": MEMBER_PARTICLES})]})
        client.post_measurements(asset.id, [{"component": "panel", "cycles": float(c), "value": float(a)}
                                            for c, a in zip(s.cycles, s.crack_m, strict=True)])
        posted += len(s.cycles)
    return posted


def track(client: ResonanceClient, name: str, model: dict, spec: datasets.Specimen, stage: float,
          every: int, seed: int, prior: str) -> Outcome:
    """Create one asset, feed every ``every``-th reading up to ``stage`` of life, score its RUL."""
    life = datasets.crossing_cycles(spec, datasets.VIRKLER_MODEL["critical_crack_m"])
    if life is None:
        raise ValueError(f"panel {spec.name} never reaches the critical crack")
    asset = client.create_asset({"name": name, "seed": seed, "components": [_component(model, {})]})
    readings = [{"component": "panel", "cycles": float(c), "value": float(a)}
                for c, a in zip(spec.cycles[::every], spec.crack_m[::every], strict=True) if c <= stage * life]
    client.post_measurements(asset.id, readings)
    rul = client.read_asset_rul(asset.id, quantiles=[0.05, 0.5, 0.95]).model_dump()["components"][0]
    q = rul["rul_cycles"]["quantiles"]
    truth = life - readings[-1]["cycles"]
    lo, med, hi = (q[k] if q[k] is not None else float("inf") for k in ("0.05", "0.5", "0.95"))
    return Outcome(prior, spec.name, abs(med - truth) / truth, lo <= truth <= hi, (hi - lo) / truth)


def run(client: ResonanceClient, panels: Sequence[datasets.Specimen], stage: float = 0.25, every: int = 4,
        fleet: str | None = None) -> list[Outcome]:
    """The whole comparison; ``panels`` are split into members (even positions) and new assets (odd)."""
    fleet = fleet or f"virkler-{uuid.uuid4().hex[:8]}"
    members, new = list(panels[0::2]), list(panels[1::2])
    baseline = independent_prior(members)
    posted = post_members(client, fleet, members, baseline)
    fit = client.fit_fleet_prior(fleet)
    if fit.status == "running":
        fit = client.wait_for_fleet_fit(fit)
    if fit.status != "succeeded":
        raise RuntimeError(f"the fleet fit did not succeed: {fit.model_dump()}")
    print(f"fleet {fleet}: {len(members)} members, {posted} readings; fitted mean {np.round(fit.mean, 3).tolist()}")
    out = []
    for j, s in enumerate(new):
        sd = fit.noise.measurement_noise_m if fit.noise is not None else READING_SD_M
        first = {"crack_m": {"mean": float(s.crack_m[0]), "sd": sd}}
        from_fleet = {**datasets.VIRKLER_MODEL, "prior": {"from_fleet": fleet, **first}}
        independent = {**datasets.VIRKLER_MODEL, "measurement_noise_m": READING_SD_M,
                       "prior": {"crack_m": {"mean": float(s.crack_m[0]), "sd": READING_SD_M}, **baseline}}
        out.append(track(client, f"new-{s.name}-fleet", from_fleet, s, stage, every, j, "from_fleet"))
        out.append(track(client, f"new-{s.name}-independent", independent, s, stage, every, j, "independent"))
    return out


def summary(outcomes: Sequence[Outcome]) -> dict[str, dict[str, float]]:
    """Per prior: median relative error, coverage of the 90 % interval, median relative width."""
    out = {}
    for prior in dict.fromkeys(o.prior for o in outcomes):
        rs = [o for o in outcomes if o.prior == prior]
        out[prior] = {"n": len(rs), "median_error": statistics.median(o.relative_error for o in rs),
                      "coverage_90": sum(o.covered for o in rs) / len(rs),
                      "median_width": statistics.median(o.relative_width for o in rs)}
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default=None, help="service URL (default RESONANCE_URL or http://127.0.0.1:8000)")
    ap.add_argument("--key", default=None, help="API key (default RESONANCE_API_KEY)")
    ap.add_argument("--stage", type=float, default=0.25, help="fraction of life at which the RUL is read")
    ap.add_argument("--every", type=int, default=4, help="feed the new assets every n-th reading")
    ap.add_argument("--panels", type=int, default=68, help="use the first n panels (members and new alike)")
    ap.add_argument("--data", type=Path, default=datasets.VIRKLER_CSV,
                    help="CSV of specimen,cycles,crack_length_mm (default ../shared/data/virkler/virkler.csv)")
    args = ap.parse_args(argv)
    try:
        panels = datasets.virkler(args.data)[: args.panels]
    except FileNotFoundError as exc:
        print(f"{exc}\n{DATA_HINT}", file=sys.stderr)
        return 2
    with ResonanceClient(args.url, args.key, timeout=300.0) as client:
        outcomes = run(client, panels, args.stage, args.every)
    print(f"at {args.stage:.0%} of life (every {args.every}th reading):")
    for prior, s in summary(outcomes).items():
        print(f"  {prior:12s} {s['n']:3d} assets: median |relative RUL error| {s['median_error']:.1%}, "
              f"90 % coverage {s['coverage_90']:.2f}, median width / true RUL {s['median_width']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
