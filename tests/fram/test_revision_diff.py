"""What changed between two revisions of a system (app.fram.revision_diff, SPEC §8.1), checked against
the coupling analysis and allocation computed here on each definition directly."""

from __future__ import annotations

from typing import Any

import pytest

from app.fram.allocation import allocate_particles
from app.fram.analysis import analyse
from app.fram.definition import SystemDefinition
from app.fram.revision_diff import REFERENCE_PARTICLES_PER_UNIT, RevisionState, revision_changes, summary_line
from tests.factories import steam_turbine


def _unit(body: dict[str, Any], uid: str) -> dict[str, Any]:
    return next(u for u in body["units"] if u["id"] == uid)


def _state(body: dict[str, Any]) -> RevisionState:
    defn = SystemDefinition.model_validate(body)
    return RevisionState(defn, analyse(defn))


def _losses(body: dict[str, Any]) -> dict[str, float]:
    return {u["id"]: u["coupling_loss"] for u in analyse(SystemDefinition.model_validate(body))["units"]}


def _per_unit(changes: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {u["id"]: u for u in changes["per_unit"]}


def without_f5_resource() -> tuple[dict[str, Any], dict[str, Any]]:
    """The steam turbine, and the same with f5's Resource label ("bearing oil film", which f13 puts
    out) taken away: that removes the coupling f13 -> f5 and nothing else."""
    before, after = steam_turbine(), steam_turbine()
    assert _unit(before, "f5")["resource"] == ["bearing oil film"]
    _unit(after, "f5")["resource"] = []
    return before, after


def test_removing_a_resource_label_removes_its_coupling_and_moves_the_losses_computed_directly():
    before, after = without_f5_resource()
    changes = revision_changes(_state(before), _state(after))

    assert changes["units"] == {"added": [], "removed": [], "edited": ["f5"], "edited_fields": {"f5": ["resource"]}}
    assert changes["couplings"]["added"] == [] and changes["couplings"]["changed"] == []
    assert changes["couplings"]["removed"] == [
        {"source": "f13", "target": "f5", "weight": 0.8, "labels": ["bearing oil film"], "aspects": ["resource"]}]
    assert changes["summary"] == "1 unit edited, 1 coupling removed"
    assert changes["system_fields"] == []

    old, new = _losses(before), _losses(after)
    ids = list(old)
    n = len(ids)
    old_alloc = allocate_particles(5000 * n, ids, old)
    new_alloc = allocate_particles(5000 * n, ids, new)
    per_unit = _per_unit(changes)
    assert list(per_unit) == ids
    for uid in ids:
        got = per_unit[uid]
        assert got["coupling_loss"] == {"before": pytest.approx(old[uid], rel=1e-12),
                                        "after": pytest.approx(new[uid], rel=1e-12)}
        assert got["relative_disturbance"] == {"before": pytest.approx(old[uid] / max(old.values()), rel=1e-12),
                                               "after": pytest.approx(new[uid] / max(new.values()), rel=1e-12)}
        assert got["allocation"] == {"before": old_alloc[uid], "after": new_alloc[uid]}
        assert ("coupling_loss" in got["changed"]) == (old[uid] != new[uid])
        assert ("allocation" in got["changed"]) == (old_alloc[uid] != new_alloc[uid])
        assert got["status"] == ("edited" if uid == "f5" else "unchanged")
    # f13 loses an out-neighbour and f5 an in-neighbour; units away from them keep their loss
    unchanged = [uid for uid in ids if "coupling_loss" not in per_unit[uid]["changed"]]
    assert {"f1", "f4", "f7", "f10", "f11", "f12"} <= set(unchanged)
    assert "f5" not in unchanged and "f13" not in unchanged
    for uid in unchanged:
        assert per_unit[uid]["coupling_loss"]["before"] == per_unit[uid]["coupling_loss"]["after"]
    assert sum(new_alloc.values()) == REFERENCE_PARTICLES_PER_UNIT * n


def test_removing_the_override_coupling_into_f11():
    """f4 -> f11 exists only through the definition's ``couplings`` list; dropping the entry drops the edge."""
    before, after = steam_turbine(), steam_turbine()
    after["couplings"] = [c for c in after["couplings"] if (c["source"], c["target"]) != ("f4", "f11")]
    changes = revision_changes(_state(before), _state(after))
    assert changes["units"]["edited"] == []
    assert changes["couplings"]["removed"] == [
        {"source": "f4", "target": "f11", "weight": 0.6, "labels": [], "aspects": []}]
    assert changes["system_fields"] == ["couplings"]
    assert changes["summary"] == "1 coupling removed, couplings changed"
    new = _losses(after)
    assert _per_unit(changes)["f11"]["coupling_loss"]["after"] == pytest.approx(new["f11"], rel=1e-12)


def test_an_edit_that_couples_nothing_leaves_every_index_unchanged():
    """f12's Resource "cooling water" comes from no unit: changing it edits f12 and nothing else."""
    before, after = steam_turbine(), steam_turbine()
    _unit(after, "f12")["resource"] = ["chilled water"]
    _unit(after, "f12")["description"] = "Cools the oil with chilled water."
    changes = revision_changes(_state(before), _state(after))
    assert changes["units"]["edited_fields"] == {"f12": ["description", "resource"]}
    assert changes["couplings"] == {"added": [], "removed": [], "changed": []}
    assert all(u["changed"] == [] for u in changes["per_unit"])
    assert changes["summary"] == "1 unit edited"


def test_adding_a_unit():
    before, after = steam_turbine(), steam_turbine()
    after["units"].append({"id": "f14", "name": "Oil sampling", "input": ["stored lube oil"],
                           "variability": {"timing": [0.5, 0.3, 0.1, 0.1], "precision": [0.5, 0.3, 0.1, 0.1]}})
    changes = revision_changes(_state(before), _state(after))
    assert changes["units"]["added"] == ["f14"] and changes["units"]["removed"] == []
    assert [(e["source"], e["target"], e["labels"]) for e in changes["couplings"]["added"]] == [
        ("f11", "f14", ["stored lube oil"])]
    f14 = _per_unit(changes)["f14"]
    new = _losses(after)
    ids = list(new)
    assert f14["status"] == "added"
    assert f14["coupling_loss"] == {"before": None, "after": pytest.approx(new["f14"], rel=1e-12)}
    assert f14["allocation"] == {"before": None, "after": allocate_particles(5000 * 14, ids, new)["f14"]}
    assert set(f14["changed"]) == {"coupling_loss", "relative_disturbance", "allocation"}
    assert changes["summary"] == "1 unit added, 1 coupling added"


def test_removing_a_unit():
    before, after = steam_turbine(), steam_turbine()
    after["units"] = [u for u in after["units"] if u["id"] != "f10"]
    changes = revision_changes(_state(before), _state(after))
    assert changes["units"]["removed"] == ["f10"]
    removed = {(e["source"], e["target"]) for e in changes["couplings"]["removed"]}
    assert removed == {("f9", "f10"), ("f10", "f12")}
    per_unit = _per_unit(changes)
    assert list(per_unit)[-1] == "f10" and per_unit["f10"]["status"] == "removed"
    old = _losses(before)
    assert per_unit["f10"]["coupling_loss"] == {"before": pytest.approx(old["f10"], rel=1e-12), "after": None}
    assert per_unit["f10"]["allocation"]["after"] is None
    assert changes["summary"] == "1 unit removed, 2 couplings removed"


def test_an_edited_weight_table_changes_the_couplings_it_weighs():
    before, after = steam_turbine(), steam_turbine()
    after["aspect_weights"]["resource"] = 0.4
    changes = revision_changes(_state(before), _state(after))
    changed = changes["couplings"]["changed"]
    assert changed and all(c["after"]["weight"] == 0.4 and c["before"]["weight"] == 0.8 for c in changed)
    assert changes["system_fields"] == ["aspect_weights"]
    assert changes["summary"] == f"{len(changed)} couplings changed, aspect_weights changed"


def test_the_graph_is_rebuilt_when_a_state_gives_none_and_no_change_says_so():
    body = steam_turbine()
    changes = revision_changes(_state(body), _state(body))
    assert changes["summary"] == "no change"
    assert summary_line({"added": [], "removed": [], "edited": ["a", "b"]},
                        {"added": [], "removed": [1], "changed": []}, []) == "2 units edited, 1 coupling removed"
