"""A YAML mapping (``.yaml``/``.yml``): the same tables and keys as the TOML one, read into the same
mapping, and refused with the same messages at the line of the offending key."""

from __future__ import annotations

import dataclasses
import textwrap
import tomllib
from pathlib import Path

import pytest

from app.bridge.mapping import Mapping, MappingError, load_mapping
from tests.bridge.mappings import GOOD
from tests.factories import REPO

yaml = pytest.importorskip("yaml", reason="YAML mappings need PyYAML (the bridge extra)")

#: GOOD of test_mapping.py, written as YAML by hand
GOOD_YAML = """\
# a comment
broker:
  url: mqtt://broker.plant:1884
  client_id: bridge-1

service:
  url: resonance.plant:8000
  key_env: PLANT_KEY

queue:
  path: var/q.db
  limit: 50

sources:
  - name: rotor-crack
    topic: "plant/unit3/{part}/crack"
    asset: 1b2c
    component: "{part}"
    components: [rotor, casing]
    value: data.crack_mm
    unit: mm
    sigma: data.sigma_mm
    cycles: counter.cycles
    timestamp: ts

  - name: rotor-load
    kind: load
    topic: plant/unit3/rotor/load
    asset: 1b2c
    component: rotor
    value: range_kn
    unit: kN
    cycles: cycles
    timestamp: t_ms
    timestamp_unit: ms
"""

ENV = {"PLANT_KEY": "k-1"}


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def _problems(path: Path) -> list[str]:
    with pytest.raises(MappingError) as caught:
        load_mapping(path, ENV)
    return [str(p) for p in caught.value.problems]


def _line(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), start=1) if line.strip().startswith(needle))


def _settings(m: Mapping) -> dict:
    """Everything the bridge runs with, but the file's name and where its keys were written."""
    return {f.name: getattr(m, f.name) for f in dataclasses.fields(m) if f.name not in ("path", "lines")}


@pytest.mark.parametrize("suffix", [".yaml", ".yml"])
def test_a_yaml_mapping_reads_as_its_toml_twin(tmp_path: Path, suffix: str):
    toml = load_mapping(_write(tmp_path, "mapping.toml", GOOD), ENV)
    got = load_mapping(_write(tmp_path, "mapping" + suffix, GOOD_YAML), ENV)
    assert _settings(got) == _settings(toml)
    assert got.sources[1].load_kind == "delta_p_n" and got.filters == ("plant/unit3/+/crack", "plant/unit3/rotor/load")


def test_the_example_mapping_as_yaml_reads_as_the_toml_one(tmp_path: Path):
    example = REPO / "examples" / "bridge" / "steam_turbine.toml"
    env = {"RESONANCE_BRIDGE_ASSET": "a-1"}
    as_yaml = _write(tmp_path, "steam_turbine.yaml", yaml.safe_dump(tomllib.loads(example.read_text())))
    assert _settings(load_mapping(as_yaml, env)) == _settings(load_mapping(example, env))


def test_a_bad_yaml_entry_is_refused_at_its_line(tmp_path: Path):
    text = GOOD_YAML.replace("unit: kN", "unit: inch")
    file = _write(tmp_path, "mapping.yaml", text)
    assert _problems(file) == [f"{file}:{_line(text, 'unit: inch')}: sources[1].unit: a load is a stress range in "
                               "MPa or a force range in N or kN, not 'inch'"]


def test_schema_problems_of_a_yaml_mapping_are_reported_at_once_with_their_lines(tmp_path: Path):
    text = GOOD_YAML.replace("limit: 50", "limit: 0").replace("timestamp_unit: ms", "timestamp_unit: ms\n    cylces: x")
    file = _write(tmp_path, "mapping.yaml", text)
    problems = _problems(file)
    assert f"{file}:{_line(text, 'limit')}: queue.limit: Input should be greater than or equal to 1" in problems
    assert any(p.startswith(f"{file}:{_line(text, 'cylces')}: sources[1].cylces: unknown key (did you mean "
                            "'cycles'?)") for p in problems), problems


def test_a_missing_yaml_key_points_at_its_table(tmp_path: Path):
    text = GOOD_YAML.replace("  client_id: bridge-1\n", "")
    file = _write(tmp_path, "mapping.yml", text)
    assert _problems(file) == [f"{file}:{_line(text, 'broker:')}: broker.client_id: is missing"]


def test_yaml_syntax_a_key_given_twice_and_a_list_at_the_top_are_refused_with_their_lines(tmp_path: Path):
    broken = GOOD_YAML.replace("  limit: 50", "  limit: [50")
    (problem,) = _problems(_write(tmp_path, "a.yaml", broken))
    assert ": not valid YAML:" in problem and problem.startswith(f"{tmp_path / 'a.yaml'}:")
    twice = GOOD_YAML.replace("  limit: 50", "  limit: 50\n  limit: 60")
    file = _write(tmp_path, "b.yaml", twice)
    assert _problems(file) == [f"{file}:{_line(twice, 'limit: 60')}: queue.limit: given twice "
                               f"(first at line {_line(twice, 'limit: 50')})"]
    file = _write(tmp_path, "c.yaml", "- broker: {}\n")
    assert _problems(file) == [f"{file}:1: a mapping file holds tables at its top (broker:, service:, sources: …), "
                               "not a list or a value"]
