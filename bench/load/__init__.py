"""The load test (``make load``): Locust users against the service as ``make run`` starts it.

``locustfile.py`` holds the users (mixed ingest over JSON batches, NDJSON and the WebSocket,
and reads of state, RUL and history), ``run.py`` the driver that starts the service, runs
Locust headless, checks the outcome (no 5xx, every acknowledged measurement stored exactly
once) and writes the figures into docs/benchmarks.md, and ``results.py`` the pure pieces both
share (percentiles, the reconciliation of acknowledged and stored measurements, the report).
"""
