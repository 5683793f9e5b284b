# Scale-out deployment: one Redis, one or more API replicas, N workers, one store volume.
#   docker compose up -d --scale worker=4
# The `store` service builds the store into the volume once (resumable) before the api starts:
# each object's work is a task for the workers (`graspdb store build --cluster`), so the build
# scales with them; the workers start without a store and load it once it is built. To (re)build
# the store alone with N workers: docker compose up -d --scale worker=N worker && docker compose run --rm store
# (any machine with the store volume mounted and `graspdb worker` on this Redis joins the build).
# Project name: the directory's, or `docker compose -p NAME` (no top-level `name:`, so the file
# validates with Compose v2 and with the Compose-spec v1.29 `docker-compose` alike).
x-graspdb: &graspdb
  build: .
  image: graspdb:latest
  environment:
    GRASPDB_REDIS_URL: redis://redis:6379/0
    GRASPDB_STORE: /data/store
    GRASPDB_PROFILE: ${GRASPDB_PROFILE:-small}
    GRASPDB_API_KEY: ${GRASPDB_API_KEY:-}
  volumes:
    - store:/data
  restart: unless-stopped

services:
  redis:
    image: redis:7
    # AOF, fsync once a second: a crash of Redis loses no accepted job, one of the machine at most
    # the last second ("always": not even that, for one fsync per write on every request's path).
    # noeviction: a full Redis refuses new jobs (503) instead of silently dropping queued ones.
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec",
              "--maxmemory-policy", "noeviction", "--save", ""]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  store:
    <<: *graspdb
    # Verify is seconds; a build only happens on an empty (or damaged) volume, and resumes.
    # The objects are built by the worker service's containers; the model stages run here.
    command: ["sh", "-c", "graspdb store verify /data/store || graspdb store build --profile \"$${GRASPDB_PROFILE}\" --out /data/store --cluster"]
    depends_on:
      redis:
        condition: service_healthy
    restart: "no"

  api:
    <<: *graspdb
    command: ["graspdb", "serve", "--workers", "0", "--host", "0.0.0.0", "--port", "8000", "--no-build"]
    ports:
      - "${GRASPDB_PORT:-8000}:8000"
    depends_on:
      redis:
        condition: service_healthy
      store:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/readyz"]
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 30s

  worker:
    <<: *graspdb
    command: ["graspdb", "worker", "--concurrency", "${GRASPDB_WORKER_CONCURRENCY:-1}"]
    # Not waiting for the store: the workers build it (store build --cluster).
    depends_on:
      redis:
        condition: service_healthy
    # Warm shutdown lets the running item finish; after this, SIGKILL (its item is re-delivered).
    stop_grace_period: 60s
    # Healthy while this container's worker heartbeat in Redis is fresh (written every 5 s).
    healthcheck:
      test: ["CMD", "python", "-c", "import os, sys, redis; from workers.celery_app import live_workers; r = redis.Redis.from_url(os.environ['GRASPDB_REDIS_URL']); sys.exit(0 if any(n.endswith('@' + os.environ['HOSTNAME']) for n in live_workers(r)) else 1)"]
      interval: 15s
      timeout: 10s
      retries: 4
      start_period: 60s

volumes:
  store:
  redis-data:
