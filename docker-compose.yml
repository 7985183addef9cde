# Scale-out mode: PostgreSQL, Redis, the API and N workers.
#   umask 077; for v in REHAB_SECRET_KEY REHAB_AUDIT_KEY POSTGRES_PASSWORD; do
#     echo "$v=$(openssl rand -hex 32)"; done > .env
#   docker compose up --build --scale worker=3
# Same code as `make run`; REHAB_DATABASE_URL and REHAB_REDIS_URL switch it to
# PostgreSQL, PriorityRedisHuey (queue "rehab-priority") and the Redis Streams bus.
#
# Secrets: REHAB_SECRET_KEY, REHAB_AUDIT_KEY and POSTGRES_PASSWORD come from the
# environment or the `.env` file beside this one (never committed, mode 0600); compose
# refuses to start without them: there is no default password. The
# first admin's password is written to /data/initial-admin-password in the api
# container (mode 0600), not to the log:
#   docker compose exec api cat /data/initial-admin-password
x-app-env: &app-env
  REHAB_ENV: production
  REHAB_SECRET_KEY: ${REHAB_SECRET_KEY:?set REHAB_SECRET_KEY (32+ random characters) in .env}
  REHAB_AUDIT_KEY: ${REHAB_AUDIT_KEY:?set REHAB_AUDIT_KEY (32+ random characters) in .env}
  REHAB_DATABASE_URL: postgresql+psycopg://rehab:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}@postgres:5432/rehab
  REHAB_REDIS_URL: redis://redis:6379/0
  REHAB_DATA_DIR: /data

services:
  postgres:
    image: postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_USER: rehab
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}
      POSTGRES_DB: rehab
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U rehab -d rehab"]
      interval: 5s
      timeout: 3s
      retries: 20

  redis:
    image: redis:7
    restart: unless-stopped
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  # the schema, once, before the API and the workers use it
  migrate:
    build: .
    command: ["rehab", "migrate"]
    restart: "no"
    environment:
      <<: *app-env
    depends_on:
      postgres: { condition: service_healthy }

  api:
    build: .
    command: ["rehab", "api", "--host", "0.0.0.0", "--port", "8000"]
    restart: unless-stopped
    stop_signal: SIGTERM
    stop_grace_period: 10s
    environment:
      <<: *app-env
    # 8001: the control gateway, a child of `rehab api` serving only session control, so
    # that the dashboard's e-stop does not queue behind reads (README, "Safety"). Behind a
    # proxy on another address, set REHAB_CONTROL_ORIGINS (the dashboard's origin) and
    # REHAB_CONTROL_PUBLIC_URL (the gateway as the browser sees it).
    ports:
      - "8000:8000"
      - "8001:8001"
    volumes:
      - apidata:/data
    depends_on:
      migrate: { condition: service_completed_successfully }
      postgres: { condition: service_healthy }
      redis: { condition: service_healthy }
    # readiness (the image's HEALTHCHECK too): database, queue, Redis and a live worker;
    # a reverse proxy in front would wait for `api: { condition: service_healthy }`
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/ready', timeout=4)"]
      interval: 10s
      timeout: 5s
      start_period: 30s
      retries: 10

  worker:
    build: .
    command: ["rehab", "worker"]
    restart: unless-stopped
    environment:
      <<: *app-env
      # viser and the control endpoint bind inside the compose network only;
      # the API reaches them by this container's hostname.
      REHAB_VISER_BIND_HOST: 0.0.0.0
    # SIGTERM: the worker protective-stops its sessions first (each commits what it has
    # and ends `interrupted`, cause "server shutdown"; `resume` continues it), then the
    # queue stops; it exits within a few seconds, well inside the grace period.
    stop_signal: SIGTERM
    stop_grace_period: 20s
    volumes:
      - workerdata:/data
    # not on the API: the API is ready only once a worker beats (that would wait forever)
    depends_on:
      migrate: { condition: service_completed_successfully }
      postgres: { condition: service_healthy }
      redis: { condition: service_healthy }
    healthcheck:
      test: ["CMD", "python", "-c", "import redis,os; redis.Redis.from_url(os.environ['REHAB_REDIS_URL']).ping()"]
      interval: 10s
      timeout: 5s
      retries: 10
    deploy:
      replicas: 2

volumes:
  pgdata:
  redisdata:
  apidata:
  workerdata:
