# Scale-out mode: PostgreSQL, Redis, the API and N workers.
#   docker compose up --build --scale worker=3
# Same code as `make run`; REHAB_DATABASE_URL and REHAB_REDIS_URL switch it to
# PostgreSQL, RedisHuey and the Redis Streams bus.
x-app-env: &app-env
  REHAB_ENV: production
  REHAB_SECRET_KEY: ${REHAB_SECRET_KEY:?set REHAB_SECRET_KEY to 32+ random characters}
  REHAB_DATABASE_URL: postgresql+psycopg://rehab:${POSTGRES_PASSWORD:-rehab}@postgres:5432/rehab
  REHAB_REDIS_URL: redis://redis:6379/0
  REHAB_DATA_DIR: /data

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: rehab
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-rehab}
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
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  api:
    build: .
    command: ["rehab", "api", "--host", "0.0.0.0", "--port", "8000"]
    stop_signal: SIGTERM
    stop_grace_period: 10s
    environment:
      <<: *app-env
    ports:
      - "8000:8000"
    volumes:
      - apidata:/data
    depends_on:
      postgres: { condition: service_healthy }
      redis: { condition: service_healthy }
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
      interval: 10s
      timeout: 5s
      retries: 10

  worker:
    build: .
    command: ["rehab", "worker"]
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
    depends_on:
      api: { condition: service_healthy }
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
