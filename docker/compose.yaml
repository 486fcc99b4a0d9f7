# Resonance on several machines' worth of processes: PostgreSQL, a one-shot migration, N API
# replicas and HAProxy balancing by least connections. Start from the repository root:
#   cp .env.example docker/.env   # then set the passwords and keys
#   docker compose -f docker/compose.yaml up -d
# Compose reads .env from the project directory, the folder of the first -f file (docker/),
# not from the working directory.
# docs/deploy.md explains every service and the sizing.
name: resonance

services:
  db:
    image: postgres:15.8-bookworm
    environment:
      POSTGRES_DB: resonance
      POSTGRES_USER: resonance
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U resonance -d resonance"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  migrate:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: resonance:local
    command: ["sh", "-c", "alembic upgrade head && python -m app.seed examples/steam_turbine.json"]
    environment:
      DATABASE_URL: postgresql+psycopg://resonance:${POSTGRES_PASSWORD}@db:5432/resonance
      # the example system belongs to SEED_TENANT, or else to the first tenant of PHM_API_KEYS
      PHM_API_KEYS: ${PHM_API_KEYS:?set PHM_API_KEYS in .env}
      SEED_TENANT: ${SEED_TENANT:-}
    depends_on:
      db:
        condition: service_healthy
    restart: "no"

  api:
    image: resonance:local
    command: ["sh", "-c", "rm -rf $$METRICS_DIR && mkdir -p $$METRICS_DIR && export PROMETHEUS_MULTIPROC_DIR=$$METRICS_DIR && exec python -m app.serve --host 0.0.0.0 --port 8000 --workers $$WORKERS"]
    environment:
      DATABASE_URL: postgresql+psycopg://resonance:${POSTGRES_PASSWORD}@db:5432/resonance
      PHM_API_KEYS: ${PHM_API_KEYS:?set PHM_API_KEYS in .env}
      WORKERS: ${WORKERS:-2}
      LOG_LEVEL: ${LOG_LEVEL:-INFO}
      SESSION_CACHE_SIZE: ${SESSION_CACHE_SIZE:-64}
    depends_on:
      migrate:
        condition: service_completed_successfully
      db:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      timeout: 3s
      retries: 6
    deploy:
      replicas: ${API_REPLICAS:-2}
    # a stop takes at most the grace period (10 s) + 10 s (docs/serving.md); Docker's default is 10 s
    stop_grace_period: 30s
    restart: unless-stopped

  proxy:
    image: haproxy:2.8.10-alpine
    volumes:
      - ./haproxy.cfg:/usr/local/etc/haproxy/haproxy.cfg:ro
    ports:
      - "${PUBLIC_PORT:-8000}:8000"
    depends_on:
      api:
        condition: service_healthy
    restart: unless-stopped

  # The plant-data bridge (docs/bridge.md), started with its profile:
  #   docker compose -f docker/compose.yaml --profile bridge up -d
  # A mosquitto broker, published on the host's loopback (MQTT_PORT), and the bridge from its
  # topics into the API through the proxy, with the mapping examples/bridge/steam_turbine.toml.
  mosquitto:
    image: eclipse-mosquitto:2.0.20
    profiles: ["bridge"]
    volumes:
      - ./mosquitto.conf:/mosquitto/config/mosquitto.conf:ro
      - mqttdata:/mosquitto/data
    ports:
      - "127.0.0.1:${MQTT_PORT:-1883}:1883"
    healthcheck:
      test: ["CMD", "mosquitto_sub", "-t", "$$SYS/broker/uptime", "-C", "1", "-W", "3"]
      interval: 10s
      timeout: 5s
      retries: 6
    restart: unless-stopped

  bridge:
    image: resonance:local
    profiles: ["bridge"]
    command: ["resonance", "bridge", "/srv/bridge/mapping.toml"]
    environment:
      RESONANCE_BRIDGE_BROKER: mqtt://mosquitto:1883
      RESONANCE_URL: http://proxy:8000
      # a key of PHM_API_KEYS, of the tenant that holds the asset
      RESONANCE_API_KEY: ${BRIDGE_API_KEY:-}
      RESONANCE_BRIDGE_ASSET: ${BRIDGE_ASSET:-}
      RESONANCE_BRIDGE_QUEUE: /srv/var/bridge/queue.db
      RESONANCE_BRIDGE_LISTEN: 0.0.0.0:9108
      LOG_LEVEL: ${LOG_LEVEL:-INFO}
    volumes:
      - ../examples/bridge/steam_turbine.toml:/srv/bridge/mapping.toml:ro
      # the local queue: what the broker handed over and the API has not stored yet
      - bridgequeue:/srv/var
    depends_on:
      mosquitto:
        condition: service_healthy
      proxy:
        condition: service_started
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:9108/healthz')"]
      interval: 10s
      timeout: 3s
      retries: 6
    # a stop finishes the post in flight; the queue and the broker keep the rest
    stop_grace_period: 30s
    restart: unless-stopped

volumes:
  pgdata:
  mqttdata:
  bridgequeue:
