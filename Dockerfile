# One image for the API and the workers (scale-out mode, see docker-compose.yml).
# Three stages: the dashboard is built on a supported Node LTS, the Python virtual
# environment from the runtime lock only (hash-checked, no development package), and
# the final image carries that environment, the migrations and nothing else.

# --- 1. the dashboard (static files) ------------------------------------------------------
FROM node:22-bookworm-slim AS ui
WORKDIR /src
COPY frontend/ frontend/
RUN mkdir -p backend && cd frontend && npm ci --no-audit --no-fund && npm run build

# --- 2. the virtual environment: runtime lock + the package, not editable -------------------
FROM python:3.11-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m venv /opt/rehab
WORKDIR /src
COPY requirements/runtime.txt requirements/runtime.txt
RUN /opt/rehab/bin/pip install --require-hashes --no-deps -r requirements/runtime.txt
COPY pyproject.toml README.md LICENSE ./
COPY backend/ backend/
COPY sim/ sim/
COPY --from=ui /src/backend/static backend/static
# a wheel built and installed (not `-e`): the image does not need the source tree
RUN /opt/rehab/bin/pip install --no-deps . && /opt/rehab/bin/pip check

# --- 3. the image ---------------------------------------------------------------------------
FROM python:3.11-slim-bookworm
ENV PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 PATH=/opt/rehab/bin:$PATH \
    REHAB_DATA_DIR=/data
RUN groupadd --system --gid 10001 rehab \
    && useradd --system --uid 10001 --gid rehab --home-dir /app --no-create-home rehab \
    && mkdir -p /data && chown rehab:rehab /data
COPY --from=build /opt/rehab /opt/rehab
WORKDIR /app
# `rehab migrate` finds alembic.ini and migrations/ in the working directory
COPY alembic.ini ./
COPY migrations/ migrations/
USER rehab:rehab
EXPOSE 8000 8001
# readiness, not liveness: the database, the queue (and Redis) answer and a worker was heard
# from. This is the API's check; the worker service in docker-compose.yml sets its own.
HEALTHCHECK --interval=10s --timeout=5s --start-period=30s --retries=5 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/ready', timeout=4)"]
CMD ["rehab", "api", "--host", "0.0.0.0", "--port", "8000"]
