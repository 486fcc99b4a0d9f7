"""Schemas of ``GET /v1/assets/summary``: every asset's ranking figures, riskiest first (docs/ui.md)."""

from __future__ import annotations

from pydantic import BaseModel, Field


class ComponentSummary(BaseModel):
    """One component's figures: its RUL quantiles (null where that quantile never fails) and its crack."""

    id: str
    unit_id: str | None = None
    fleet: str | None = Field(None, description="The component's fleet label (its own, else the asset's; SPEC §6).")
    rul_q05_cycles: float | None = Field(description="The component's RUL 5 % quantile (cycles from its clock).")
    rul_median_cycles: float | None
    crack_m: float = Field(description="The posterior-mean crack length now (m).")
    critical_crack_m: float = Field(description="The critical crack length the RUL counts to (m).")
    crack_ratio: float | None = Field(description="crack_m ÷ critical_crack_m.")
    inspected: bool = Field(description="At least one reading has been applied to the component.")


class AssetSummary(BaseModel):
    """One asset's ranking figures, computed from its sessions at ``version`` as ``GET /rul`` would."""

    asset_id: str
    name: str
    rul_q05_cycles: float | None = Field(
        description="The system RUL's 5 % quantile (first failure of the components), cycles; null when "
                    "more than 95 % of it never fails.")
    rul_median_cycles: float | None
    rul_q95_cycles: float | None
    failure_probability: float = Field(description="P(system RUL ≤ horizon_cycles).")
    driving_component: str = Field(description="The component of smallest RUL 5 % quantile.")
    crack_ratio: float | None = Field(description="The driving component's crack ÷ its critical crack length.")
    inspected: bool = Field(description="Some component has a reading; false for an asset never inspected.")
    version: int = Field(description="The asset's version the figures are of.")
    system_id: str | None = None
    fleet: str | None = None
    labels: list[str] = Field(description="The asset's labels, sorted (``test-record``: a "
                                                                "run-to-failure test record).")
    as_of_cycles: float = Field(description="The latest clock of its components (cycles).")
    components: list[ComponentSummary]


class AssetSummaries(BaseModel):
    """A page of the tenant's assets by ``rul_q05_cycles`` ascending, never-inspected assets and those
    without a finite RUL 5 % quantile last."""

    items: list[AssetSummary]
    total: int = Field(description="The assets the label filters keep.")
    excluded: int = Field(description="The tenant's assets the label filters leave out (label, exclude_label).")
    horizon_cycles: float = Field(description="The horizon the failure probabilities are for: the one asked, "
                                              "else the default (horizon_default).")
    horizon_default: bool = Field(description="No horizon was asked: horizon_cycles is the median over the "
                                              "inspected assets of their RUL median, to two significant digits.")
    median_rul_cycles: float | None = Field(description="The median over the inspected assets of their RUL median.")
    saturated_fraction: float = Field(
        description="The share of the assets kept whose failure probability within horizon_cycles is "
                    "within 0.001 of 0 or 1: above 0.8 the horizon ranks next to nothing.")
