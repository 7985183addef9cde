# One image for the API and the workers (scale-out mode, see docker-compose.yml).
FROM node:20-bookworm-slim AS ui
WORKDIR /src
COPY frontend/ frontend/
RUN mkdir -p backend && cd frontend && npm ci --no-audit --no-fund && npm run build

FROM python:3.11-slim-bookworm
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
COPY requirements.lock pyproject.toml README.md ./
RUN pip install -r requirements.lock
COPY backend/ backend/
COPY sim/ sim/
COPY migrations/ migrations/
COPY alembic.ini ./
COPY --from=ui /src/backend/static backend/static
RUN pip install --no-deps -e .
EXPOSE 8000
CMD ["rehab", "api", "--host", "0.0.0.0", "--port", "8000"]
