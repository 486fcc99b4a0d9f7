# Resonance service image. Build from the repository root:
#   docker build -f docker/Dockerfile -t resonance .
#   docker run -p 8000:8000 -v resonance-data:/srv/var resonance
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 \
    DATABASE_URL=sqlite:////srv/var/resonance.db HOST=0.0.0.0 PORT=8000 WORKERS=2
WORKDIR /srv
COPY pyproject.toml README.md alembic.ini ./
COPY app ./app
COPY migrations ./migrations
COPY examples ./examples
RUN pip install --no-cache-dir -e '.[postgres,bridge]' && useradd --system --home /srv resonance \
    && mkdir -p /srv/var && chown resonance /srv/var
USER resonance
EXPOSE 8000
# Shell form, so the port is the container's PORT at run time (docker run -e PORT=9000 too).
HEALTHCHECK CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:${PORT}/healthz')"
# Per-process metric files summed by /metrics (docs/sessions.md); emptied at every start.
ENV METRICS_DIR=/tmp/resonance-metrics
CMD ["sh", "-c", "alembic upgrade head && python -m app.seed examples/steam_turbine.json && rm -rf $METRICS_DIR && mkdir -p $METRICS_DIR && export PROMETHEUS_MULTIPROC_DIR=$METRICS_DIR && exec python -m app.serve --host $HOST --port $PORT --workers $WORKERS"]
