"""resolved defaults: every component stores every setting, and the version of the defaults it holds

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-25

A component's ``model`` and ``estimator`` used to be stored without the settings left at their
defaults when those defaults were null, and a setting added to the engine after a component was
stored reached it with its default of the day. From now on a component stores every setting,
resolved at creation, with ``defaults_version`` (app.estimation.defaults.DEFAULTS_VERSION), so a
later change of a default reaches new components only and a stored one replays as it did.

This revision writes into every stored component the settings it does not hold, with the
values that applied to it until now (version 1's defaults, written out below: they must not
follow later code); its particle count and disturbance scale are its own columns already. A
setting the component holds is never changed. Going back drops the column and keeps the written
settings, which are the values the earlier code applied.
"""
import json
from typing import Any

import sqlalchemy as sa
from alembic import op

revision = '0009'
down_revision = '0008'
branch_labels = None
depends_on = None

#: Version 1's defaults of the estimator (its particle count and disturbance scale are columns of the row).
ESTIMATOR_V1: dict[str, Any] = {
    "resampler": "systematic", "ess_threshold": 0.5, "metropolis_rounds": 32, "disturbance_memory_cycles": None,
    "liu_west_delta": 0.98, "liu_west": "marginal", "outliers": "reject", "outlier_sigma": 8.0,
    "em": {"forgetting": 0.95, "learning_rate": 0.05, "iterations": 50, "prior_scale": None},
    "woa": {"iterations": 5, "window": 3, "worst_fraction": 0.3, "trigger_ess": 0.5},
}
#: Version 1's defaults of the model (a prior's sd, and the rate correction's variable when it has one).
MODEL_V1: dict[str, Any] = {
    "stress_ratio": 0.0, "process_noise": 0.05, "reference_cycles": 1000.0, "likelihood": "gaussian",
    "max_plausible_m": None, "rate_correction": None,
}

COMPONENTS = sa.table(
    "components", sa.column("asset_id", sa.String), sa.column("id", sa.String), sa.column("model", sa.JSON),
    sa.column("estimator", sa.JSON), sa.column("method", sa.String),
)


def _filled(stored: Any, defaults: dict[str, Any]) -> dict[str, Any]:
    """``stored`` with every key of ``defaults`` it lacks, nested objects filled the same way."""
    out = dict(stored or {})
    for key, value in defaults.items():
        if key not in out:
            out[key] = json.loads(json.dumps(value))
        elif isinstance(value, dict) and isinstance(out[key], dict):
            out[key] = _filled(out[key], value)
    return out


def resolved_model(model: Any) -> dict[str, Any]:
    out = _filled(model, MODEL_V1)
    prior = dict(out.get("prior") or {})
    for key in ("crack_m", "log10_c", "m"):
        if isinstance(prior.get(key), dict):
            prior[key] = _filled(prior[key], {"sd": 0.0})
    prior.setdefault("paris", None)
    out["prior"] = prior
    if isinstance(out.get("rate_correction"), dict):
        out["rate_correction"] = _filled(out["rate_correction"], {"variable": "crack"})
    return out


def resolved_estimator(estimator: Any, method: str) -> dict[str, Any]:
    return _filled(estimator, {"method": method, **ESTIMATOR_V1})


def upgrade() -> None:
    op.add_column('components', sa.Column('defaults_version', sa.Integer(), server_default='1', nullable=False))
    conn = op.get_bind()
    rows = conn.execute(sa.select(COMPONENTS)).all()
    for r in rows:
        conn.execute(
            COMPONENTS.update()
            .where(COMPONENTS.c.asset_id == r.asset_id, COMPONENTS.c.id == r.id)
            .values(model=resolved_model(r.model), estimator=resolved_estimator(r.estimator, r.method)))


def downgrade() -> None:
    with op.batch_alter_table('components', schema=None, recreate='never') as batch_op:  # in place
        batch_op.drop_column('defaults_version')
