# graspdb service image: the same image runs the API (`graspdb serve --workers 0`), a worker
# (`graspdb worker`) and the one-shot store build (`graspdb store build`).
FROM python:3.11-slim

# libusb: open3d's wheel links it. curl: the compose healthchecks.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 curl \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md* ./
COPY api api
COPY workers workers
COPY models_store models_store
COPY graspdb graspdb
RUN pip install --no-cache-dir .

# The store lives on a volume; the API and workers read it, the `store` service builds it.
ENV GRASPDB_STORE=/data/store \
    GRASPDB_HOST=0.0.0.0 \
    GRASPDB_PORT=8000 \
    PYTHONUNBUFFERED=1
VOLUME ["/data"]
EXPOSE 8000
CMD ["graspdb", "serve", "--workers", "0"]
