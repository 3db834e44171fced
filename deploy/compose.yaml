# fixture-service scaled out: two API replicas, a Dask scheduler, Dask workers, PostgreSQL,
# and one shared volume for the mesh blobs and job outputs. One image for API and workers.
#
#   docker compose -f deploy/compose.yaml up --build --scale worker=4
#
# Then http://localhost:8001 and http://localhost:8002 are the same service (same meshes,
# jobs, idempotency keys); put your load balancer in front of both. Change the API key and the
# database password before anything leaves a test machine (or use `secrets:`).
#
# The `fixture-data` volume must be visible at the same path (/data) to every API replica and
# every worker: workers read the STL blobs from it and write the contact meshes to it. On one
# host a named volume is that; across hosts use a shared filesystem (NFS, CephFS, EFS, a CSI
# volume with ReadWriteMany).

x-fixture-image: &fixture-image
  image: fixture-service:latest
  build:
    context: ..
    dockerfile: Dockerfile

x-api: &api
  <<: *fixture-image
  depends_on:
    postgres:
      condition: service_healthy
    scheduler:
      condition: service_started
  environment:
    FIXTURE_DATABASE_URL: postgresql://fixture:change-me@postgres:5432/fixture
    FIXTURE_EXECUTOR: tcp://scheduler:8786
    FIXTURE_API_KEYS: change-me
    FIXTURE_DATA_DIR: /data
    # Worker threads of the API process (uploads are parsed here); solves run on the workers.
    FIXTURE_WORKERS: "2"
  volumes:
    - fixture-data:/data
  restart: unless-stopped

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: fixture
      POSTGRES_PASSWORD: change-me
      POSTGRES_DB: fixture
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U fixture -d fixture"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  scheduler:
    <<: *fixture-image
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]
    environment:
      # Every lost worker reaches the service as a failed attempt (max_attempts counts it).
      DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES: "0"
    healthcheck:
      disable: true
    restart: unless-stopped

  worker:
    <<: *fixture-image
    # One solver per process (the solver is CPU-bound Python/numpy); more processes per
    # container with --nworkers, more containers with --scale worker=N.
    command: ["dask", "worker", "tcp://scheduler:8786", "--nworkers", "2", "--nthreads", "1",
              "--no-dashboard", "--memory-limit", "4GiB"]
    environment:
      OPENBLAS_NUM_THREADS: "1"
      OMP_NUM_THREADS: "1"
      MKL_NUM_THREADS: "1"
    depends_on:
      - scheduler
    volumes:
      - fixture-data:/data
    # The image's health check probes the API; a worker has none.
    healthcheck:
      disable: true
    restart: unless-stopped

  api-1:
    <<: *api
    ports: ["8001:8000"]

  api-2:
    <<: *api
    ports: ["8002:8000"]

volumes:
  fixture-data:
  postgres-data:
