"""The plant-data bridge: MQTT topics into the service, nothing lost and nothing doubled, and
results back out (docs/bridge.md; ``resonance bridge MAPPING.toml``).

- :mod:`app.bridge.mapping` reads and checks the mapping file (TOML or YAML), with the line of every problem;
- :mod:`app.bridge.readings` turns a message into readings whose ``id`` comes from its topic,
  component and payload timestamp, so a redelivered message is a duplicate at the service;
- :mod:`app.bridge.mqtt` holds the broker's persistent session (paho-mqtt, acknowledgements by hand);
- :mod:`app.bridge.queue` is the local SQLite queue a message is committed to before it is acknowledged;
- :mod:`app.bridge.intake` and :mod:`app.bridge.poster` are the two threads between them;
- :mod:`app.bridge.results` publishes RUL summaries and alert events back to the broker (``[publish]``);
- :mod:`app.bridge.ops` the metrics, health endpoints and JSON logs; :mod:`app.bridge.run` the process.

The bridge talks to the service through :mod:`app.client` alone: it imports nothing of the service.
"""
