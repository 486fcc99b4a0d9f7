"""The mapping file: what it may say, and every problem reported with the line of its key."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from app.bridge.lines import KeyLines
from app.bridge.mapping import MappingError, load_mapping
from app.bridge.topics import TopicPattern
from tests.bridge.mappings import COUNTER, GOOD
from tests.factories import REPO


def _load(tmp_path: Path, text: str, env: dict[str, str] | None = None):
    path = tmp_path / "mapping.toml"
    path.write_text(textwrap.dedent(text))
    return load_mapping(path, {"PLANT_KEY": "k-1"} if env is None else env)


def _problems(tmp_path: Path, text: str, env: dict[str, str] | None = None) -> list[str]:
    with pytest.raises(MappingError) as caught:
        _load(tmp_path, text, env)
    return [str(p) for p in caught.value.problems]


def _line(text: str, needle: str, after: str | None = None) -> int:
    lines = text.splitlines()
    start = lines.index(after) if after is not None else 0
    return next(i for i, line in enumerate(lines) if i >= start and line.startswith(needle)) + 1


def test_a_good_mapping_reads_into_sources_and_settings(tmp_path: Path):
    m = _load(tmp_path, GOOD)
    assert (m.broker.host, m.broker.port, m.broker.tls) == ("broker.plant", 1884, False)
    assert m.service_url == "http://resonance.plant:8000" and m.service_key == "k-1"
    assert m.queue.limit == 50 and m.listen == ("127.0.0.1", 9108)
    assert m.filters == ("plant/unit3/+/crack", "plant/unit3/rotor/load")
    crack, load = m.sources
    assert crack.capture == "part" and crack.components == ("rotor", "casing")
    assert crack.value == ("data", "crack_mm") and crack.convert(12.79) == 12.79 / 1000
    assert load.load_kind == "delta_p_n" and load.convert(13.2) == 13200.0 and load.timestamp_unit == "ms"
    assert [s.name for s, _ in m.matching("plant/unit3/rotor/crack")] == ["rotor-crack"]
    assert m.matching("plant/unit3/rotor/crack")[0][1] == {"part": "rotor"}
    assert m.matching("plant/unit4/rotor/crack") == []


def test_the_example_mapping_reads(tmp_path: Path):
    m = load_mapping(REPO / "examples" / "bridge" / "steam_turbine.toml",
                     {"RESONANCE_BRIDGE_ASSET": "a-1"})
    assert m.sources and all(s.asset == "a-1" for s in m.sources)
    assert {s.kind for s in m.sources} == {"crack", "load"}


def test_a_toml_syntax_error_names_its_line(tmp_path: Path):
    text = GOOD.replace('limit = 50', 'limit = = 50')
    (problem,) = _problems(tmp_path, text)
    assert problem.startswith(f"{tmp_path / 'mapping.toml'}:{_line(text, 'limit')}: not valid TOML")


def test_every_problem_is_reported_at_once_with_the_line_of_its_key(tmp_path: Path):
    text = (GOOD.replace('unit = "kN"', 'unit = "inch"')
                .replace('timestamp_unit = "ms"', 'timestamp_unit = "ms"\ncylces = "x"')
                .replace('limit = 50', 'limit = 0')
                .replace('value = "data.crack_mm"', 'value = "data..crack_mm"'))
    problems = _problems(tmp_path, text)
    file = tmp_path / "mapping.toml"
    assert problems == sorted(problems, key=lambda p: int(p.split(":")[1]))
    assert f"{file}:{_line(text, 'limit')}: queue.limit: Input should be greater than or equal to 1" in problems
    assert any(p.startswith(f"{file}:{_line(text, 'cylces')}: sources[1].cylces: unknown key (did you mean 'cycles'?)")
               for p in problems), problems
    # and, in the same go, what the schema could not see: the sources' units and paths
    value = _line(text, 'value = "data..')
    assert any(p.startswith(f"{file}:{value}: sources[0].value:") for p in problems), problems


def test_unit_path_and_kind_problems_name_their_lines(tmp_path: Path):
    text = (GOOD.replace('unit = "kN"', 'unit = "inch"')
                .replace('value = "data.crack_mm"', 'value = "data..crack_mm"')
                .replace('sigma = "data.sigma_mm"', 'sigma = "data.sigma_mm"\nstress_ratio = "r"'))
    problems = _problems(tmp_path, text)
    file = tmp_path / "mapping.toml"
    unit, value, ratio = _line(text, 'unit = "inch"'), _line(text, 'value = "data..'), _line(text, "stress_ratio")
    assert (f"{file}:{unit}: sources[1].unit: a load is a stress range in MPa or a force range in N or kN, "
            "not 'inch'") in problems
    assert any(p.startswith(f"{file}:{value}: sources[0].value: 'data..crack_mm' is not a field of the payload")
               for p in problems), problems
    assert any(p.startswith(f"{file}:{ratio}: sources[0].stress_ratio: stress_ratio belongs to a load source")
               for p in problems), problems


def test_two_sources_feeding_one_components_crack_reading_are_refused(tmp_path: Path):
    text = GOOD + """
[[sources]]
name = "rotor-crack-2"
topic = "plant/unit3/rotor/crack2"
asset = "1b2c"
component = "rotor"
value = "mm"
unit = "mm"
cycles = "n"
timestamp = "ts"
"""
    (problem,) = _problems(tmp_path, text)
    line = _line(text, 'component = "rotor"', after='name = "rotor-crack-2"')
    assert problem.startswith(f"{tmp_path / 'mapping.toml'}:{line}: sources[2].component: component 'rotor' of "
                              "asset 1b2c already takes its crack readings from sources[0] (rotor-crack)")


def test_a_second_load_source_of_a_component_is_refused_too(tmp_path: Path):
    text = GOOD.replace('component = "{part}"\ncomponents = ["rotor", "casing"]',
                        'component = "{part}"\ncomponents = ["casing"]') + """
[[sources]]
kind = "load"
topic = "plant/unit3/rotor/load2"
asset = "1b2c"
component = "rotor"
value = "mpa"
unit = "MPa"
cycles = "n"
timestamp = "ts"
"""
    (problem,) = _problems(tmp_path, text)
    assert "sources[2].component: component 'rotor' of asset 1b2c already takes its load records from sources[1]" \
        in problem


@pytest.mark.parametrize(("change", "key", "message"), [
    (('component = "{part}"\ncomponents = ["rotor", "casing"]', 'component = "{part}"'),
     'component = "{part}"', "a component taken from the topic needs the list of those it may be"),
    (('component = "{part}"', 'component = "{unit}"'), 'component = "{unit}"', "{unit} is not a capture of the topic"),
    (('topic = "plant/unit3/{part}/crack"', 'topic = "plant/#/{part}"'), 'topic = "plant/#', "'#' must be the last"),
    (('topic = "plant/unit3/{part}/crack"', 'topic = "plant/u+/{part}"'), 'topic = "plant/u+',
     "stand for whole levels"),
    (('url = "mqtt://broker.plant:1884"', 'url = "http://broker.plant"'), 'url = "http://broker',
     "starts with mqtt:// or mqtts://"),
    (('url = "mqtt://broker.plant:1884"', 'url = "mqtt://me:secret@broker.plant"'), 'url = "mqtt://me',
     "no user or password in the URL"),
    (('key_env = "PLANT_KEY"', 'key_env = "NOT_SET_ANYWHERE"'), 'key_env', "NOT_SET_ANYWHERE is not set"),
    (('asset = "1b2c"\ncomponent = "{part}"', 'asset = "${UNIT3_ASSET}"\ncomponent = "{part}"'),
     'asset = "${UNIT3_ASSET}"', "the environment variable UNIT3_ASSET is not set"),
    (('[queue]', '[http]\nlisten = "9108"\n\n[queue]'), 'listen', "write host:port"),
    (('[queue]', '[dead_letter]\ntopic = "plant/unit3/rotor/crack"\n\n[queue]'), 'topic = "plant/unit3/{part}',
     "matches the dead-letter topic"),
])
def test_a_wrong_value_is_refused_at_its_line(tmp_path: Path, change: tuple[str, str], key: str, message: str):
    assert change[0] in GOOD
    text = GOOD.replace(change[0], change[1], 1)
    problems = _problems(tmp_path, text)
    line = _line(text, key)
    assert any(p.startswith(f"{tmp_path / 'mapping.toml'}:{line}: ") and message in p for p in problems), problems


def test_a_missing_table_or_key_points_at_its_table(tmp_path: Path):
    text = GOOD.replace('client_id = "bridge-1"\n', "")
    (problem,) = _problems(tmp_path, text)
    assert problem == f"{tmp_path / 'mapping.toml'}:{_line(text, '[broker]')}: broker.client_id: is missing"
    (problem,) = _problems(tmp_path, "[broker]\nclient_id = 'x'\n")
    assert problem.endswith(": sources: is missing")


def test_environment_variables_and_their_defaults_are_substituted(tmp_path: Path):
    text = GOOD.replace('url = "mqtt://broker.plant:1884"', 'url = "${BROKER:-mqtt://fallback:1883}"')
    assert _load(tmp_path, text).broker.host == "fallback"
    assert _load(tmp_path, text, {"PLANT_KEY": "k", "BROKER": "mqtts://secure"}).broker.port == 8883


def test_an_unreadable_mapping_is_one_problem(tmp_path: Path):
    with pytest.raises(MappingError, match="cannot read the mapping"):
        load_mapping(tmp_path / "absent.toml", {})


def test_key_lines_follow_tables_arrays_dotted_keys_and_multiline_values():
    text = textwrap.dedent("""\
        top = 1
        [a]
        b.c = 2
        list = [
          "x = 1",
          "y",
        ]
        after = '''
        fake = 3
        '''
        [[s]]
        k = 1
        [s.sub]
        deep = { p = 1, q = 2 }
        [[s]]
        "quoted key" = 2
        """)
    lines = KeyLines(text)
    assert lines.line_of(("top",)) == 1
    assert lines.line_of(("a", "b", "c")) == 3
    assert lines.line_of(("a", "list", 1)) == 4
    assert lines.line_of(("a", "after")) == 8
    assert lines.line_of(("a", "fake")) == 2  # inside the string: not a key, so its table's line
    assert lines.line_of(("s", 0, "k")) == 12
    assert lines.line_of(("s", 0, "sub", "deep", "q")) == 14
    assert lines.line_of(("s", 1, "quoted key")) == 16
    assert lines.line_of(("s", 1, "missing")) == 15


def test_topic_patterns_follow_mqtts_matching_rules():
    p = TopicPattern.parse("plant/{unit}/+/#")
    assert p.filter == "plant/+/+/#"
    assert p.match("plant/u3/rotor/crack/x") == {"unit": "u3"}
    assert p.match("plant/u3/rotor") == {"unit": "u3"}  # '#' matches its parent level too
    assert p.match("plant/u3") is None
    assert TopicPattern.parse("+/x").match("$SYS/x") is None
    assert TopicPattern.parse("a/b").match("a/b/c") is None


# --- [publish]: results out --------------------------------------------------------------------------

PUBLISH = """
[publish]
tenant = "plant-a"

[publish.rul]
topic = "resonance/{tenant}/{asset}/{component}/rul"

[publish.events]
topic = "resonance/{tenant}/{asset}/{component}/alerts/{type}"
qos = 0
"""


def test_nothing_is_published_unless_the_mapping_has_a_publish_table(tmp_path: Path):
    assert _load(tmp_path, GOOD).publish is None


def test_a_publish_table_reads_into_its_topics_with_the_defaults(tmp_path: Path):
    p = _load(tmp_path, GOOD + PUBLISH).publish
    assert p is not None and p.tenant == "plant-a" and p.assets == frozenset({"1b2c"})
    assert p.rul is not None and (p.rul.qos, p.rul.retain) == (1, True)
    assert p.events is not None and (p.events.qos, p.events.retain, p.events.start) == (0, False, "now")
    assert p.rul_topic_for("1b2c", "rotor") == "resonance/plant-a/1b2c/rotor/rul"
    assert p.event_topic_for("1b2c", "rotor", "cleared") == "resonance/plant-a/1b2c/rotor/alerts/cleared"
    only = _load(tmp_path, GOOD + '\n[publish]\ntenant = "t"\n[publish.rul]\n').publish
    assert only is not None and only.events is None and only.tenant == "t"
    assert only.rul_topic_for("1b2c", "casing") == "resonance/t/1b2c/casing/rul"
    with pytest.raises(ValueError, match="no alert events"):
        only.event_topic_for("1b2c", "casing", "raised")


@pytest.mark.parametrize("topic, expect", [
    ("resonance/{tenant}/{asset}/{comp}/rul",
     "publish.rul.topic: the unknown placeholder {comp} in 'resonance/{tenant}/{asset}/{comp}/rul' "
     "(did you mean {component}?); this topic may use {tenant}, {asset}, {component}"),
    ("resonance/{asset}/{component}/{type}", "publish.rul.topic: the unknown placeholder {type}"),
    ("resonance/{}/{asset}/{component}", "publish.rul.topic: an empty placeholder {}"),
    ("resonance/{asset/{component}", "publish.rul.topic: 'resonance/{asset/{component}' has a brace outside"),
    ("resonance/+/{asset}/{component}", "publish.rul.topic: 'resonance/+/{asset}/{component}' is not a topic to "
                                        "publish to: no '+', '#' or NUL"),
    ("", "publish.rul.topic: a topic to publish to cannot be empty"),
])
def test_a_bad_topic_template_is_refused_naming_the_field_and_its_line(tmp_path: Path, topic: str, expect: str):
    text = GOOD + PUBLISH.replace('"resonance/{tenant}/{asset}/{component}/rul"', json.dumps(topic))
    (problem,) = _problems(tmp_path, text)
    line = _line(text, "topic", after="[publish.rul]")
    assert problem.startswith(f"{tmp_path / 'mapping.toml'}:{line}: {expect}"), problem


def test_a_template_naming_the_tenant_needs_one_and_a_tenant_cannot_split_a_topic(tmp_path: Path):
    (problem,) = _problems(tmp_path, GOOD + PUBLISH.replace('tenant = "plant-a"\n', ""))
    assert problem.endswith("publish.tenant: is missing: publish.rul.topic names {tenant}; give the tenant the "
                            "service's key belongs to (\"default\" for a service without keys)")
    text = GOOD + PUBLISH.replace('"plant-a"', '"plant/a"')
    (problem,) = _problems(tmp_path, text)
    assert problem.startswith(f"{tmp_path / 'mapping.toml'}:{_line(text, 'tenant')}: publish.tenant: the tenant "
                              "'plant/a' cannot go into a topic")
    # without {tenant} in any topic, none is needed
    bare = GOOD + '\n[publish.rul]\ntopic = "r/{asset}/{component}"\n'
    assert _load(tmp_path, bare).publish is not None


def test_topics_that_would_mix_components_or_loop_back_are_refused(tmp_path: Path):
    file = tmp_path / "mapping.toml"
    text = GOOD + PUBLISH.replace("{asset}/{component}/rul", "{asset}/rul")
    (problem,) = _problems(tmp_path, text)
    assert problem.startswith(f"{file}:{_line(text, 'topic', after='[publish.rul]')}: publish.rul.topic: "
                              "'resonance/{tenant}/{asset}/rul' gives the one topic 'resonance/plant-a/1b2c/rul' "
                              "to component 'rotor' of asset 1b2c and to 'casing' of 1b2c")
    events = '"resonance/{tenant}/{asset}/{component}/alerts/{type}"'
    text = GOOD + PUBLISH.replace(events, '"plant/unit3/{component}/crack"')
    (problem,) = _problems(tmp_path, text)
    assert problem.startswith(f"{file}:{_line(text, 'topic', after='[publish.events]')}: publish.events.topic: the "
                              "topic 'plant/unit3/rotor/crack' is matched by sources[0].topic "
                              "'plant/unit3/{part}/crack': the bridge would read its own results as readings")
    text = GOOD + '\n[dead_letter]\ntopic = "dl/plant-a"\n' + PUBLISH.replace(events, '"dl/{tenant}"')
    (problem,) = _problems(tmp_path, text)
    assert "publish.events.topic: 'dl/plant-a' is the dead-letter topic" in problem
    text = GOOD + PUBLISH.replace("/alerts/{type}", "/rul")
    (problem,) = _problems(tmp_path, text)
    assert "publish.events.topic: the alert events need a topic of their own" in problem


def test_an_empty_publish_table_and_unknown_keys_in_it_are_refused(tmp_path: Path):
    (problem,) = _problems(tmp_path, GOOD + '\n[publish]\ntenant = "t"\n')
    assert "publish: [publish] names what to publish: a [publish.rul] table, a [publish.events] table" in problem
    text = GOOD + PUBLISH.replace("qos = 0", "qos = 0\nretian = true")
    problems = _problems(tmp_path, text)
    assert any(p.startswith(f"{tmp_path / 'mapping.toml'}:{_line(text, 'retian')}: publish.events.retian: unknown key "
                            "(did you mean 'retain'?)") for p in problems), problems
    text = GOOD + PUBLISH.replace("qos = 0", "qos = 3")
    (problem,) = _problems(tmp_path, text)
    assert f":{_line(text, 'qos')}: publish.events.qos: Input should be less than or equal to 2" in problem
    # a problem of the schema elsewhere does not hide one of the templates
    text = GOOD.replace("limit = 50", "limit = 0") + PUBLISH.replace("{component}/rul", "{kompo}/rul")
    problems = _problems(tmp_path, text)
    assert len(problems) == 2, problems
    assert "queue.limit: Input should be greater than or equal to 1" in problems[0]
    assert "publish.rul.topic: the unknown placeholder {kompo}" in problems[1]


def test_a_publish_opcua_table_reads_with_its_defaults_and_a_bad_endpoint_is_refused_at_its_line(tmp_path: Path):
    p = _load(tmp_path, GOOD + "\n[publish]\n[publish.opcua]\n").publish
    assert p is not None and p.rul is None and p.events is None and p.opcua is not None
    assert (p.opcua.endpoint, p.opcua.namespace) == ("opc.tcp://127.0.0.1:4841/resonance/", "urn:resonance:bridge")
    assert p.components == (("1b2c", "rotor"), ("1b2c", "casing"))
    text = GOOD + '\n[publish]\n[publish.opcua]\nendpoint = "http://0.0.0.0:4841/"\n'
    (problem,) = _problems(tmp_path, text)
    assert problem.startswith(f"{tmp_path / 'mapping.toml'}:{_line(text, 'endpoint')}: publish.opcua.endpoint: "
                              "'http://0.0.0.0:4841/' is not an OPC UA endpoint")


def test_the_queue_durability_and_the_linger_have_defaults_and_bounds(tmp_path: Path):
    m = _load(tmp_path, GOOD)
    assert m.queue.synchronous == "normal" and m.service.linger_ms == 100.0
    m = _load(tmp_path, GOOD.replace("limit = 50", 'limit = 50\nsynchronous = "full"')
              .replace('key_env = "PLANT_KEY"', 'key_env = "PLANT_KEY"\nlinger_ms = 0'))
    assert m.queue.synchronous == "full" and m.service.linger_ms == 0.0
    (problem,) = _problems(tmp_path, GOOD.replace("limit = 50", 'limit = 50\nsynchronous = "off"'))
    assert "queue.synchronous: Input should be 'normal' or 'full'" in problem


def test_a_cycle_counter_source_feeds_the_readings_that_map_no_cycles(tmp_path: Path):

    without = GOOD.replace('cycles = "counter.cycles"\n', "", 1)
    m = _load(tmp_path, without + COUNTER)
    counter = m.sources[-1]
    assert counter.kind == "cycles" and counter.value == ("count",) and m.sources[0].cycles == ()
    assert "plant/unit3/+/cycles" in m.filters
    (problem,) = _problems(tmp_path, without)
    assert "sources[0].cycles: is missing: give the payload's field of the cycles, or map a cycle counter of " \
           "component 'rotor'" in problem
    problems = _problems(tmp_path, without + COUNTER.replace('value = "count"', 'value = "count"\nunit = "mm"'))
    assert any("sources[2].unit: a cycle counter's payload gives the count (value) alone" in p for p in problems)
    problems = _problems(tmp_path, without + COUNTER + COUNTER.replace('name = "rotor-cycles"', 'name = "again"'))
    assert any("already takes its cycle counts from sources[2]" in p for p in problems), problems
    (problem,) = _problems(tmp_path, GOOD + COUNTER.replace('topic = "plant/unit3/{part}/cycles"',
                                                            'sparkplug = "g/n/d"'))
    assert "sources[2].kind: a cycle counter of its own reads an MQTT topic" in problem
