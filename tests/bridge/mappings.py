"""A complete, valid mapping file the bridge tests start from and change one key of."""

GOOD = """\
# a comment
[broker]
url = "mqtt://broker.plant:1884"
client_id = "bridge-1"

[service]
url = "resonance.plant:8000"
key_env = "PLANT_KEY"

[queue]
path = "var/q.db"
limit = 50

[[sources]]
name = "rotor-crack"
topic = "plant/unit3/{part}/crack"
asset = "1b2c"
component = "{part}"
components = ["rotor", "casing"]
value = "data.crack_mm"
unit = "mm"
sigma = "data.sigma_mm"
cycles = "counter.cycles"
timestamp = "ts"

[[sources]]
name = "rotor-load"
kind = "load"
topic = "plant/unit3/rotor/load"
asset = "1b2c"
component = "rotor"
value = "range_kn"
unit = "kN"
cycles = "cycles"
timestamp = "t_ms"
timestamp_unit = "ms"
"""

#: A cycle-counter source for the rotor and the casing, appended to a mapping without the readings' own cycles.
COUNTER = """
[[sources]]
name = "rotor-cycles"
kind = "cycles"
topic = "plant/unit3/{part}/cycles"
asset = "1b2c"
component = "{part}"
components = ["rotor", "casing"]
value = "count"
"""
