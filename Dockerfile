# fixture-service: the HTTP API (python -m service) with its solver worker processes.
#   docker build -t fixture-service .
#   docker run -p 8000:8000 -v fixture-data:/data -e FIXTURE_API_KEYS=change-me fixture-service
# (it listens on all interfaces, so it refuses to start without API keys unless
# FIXTURE_ALLOW_REMOTE_WITHOUT_KEYS=true says otherwise)
# The same image is a Dask scheduler or worker for the scale-out set-up (deploy/compose.yaml):
#   docker run ... fixture-service dask scheduler
#   docker run -v fixture-data:/data ... fixture-service dask worker tcp://scheduler:8786
FROM python:3.11-slim

# FIXTURE_HOST: all interfaces inside the container (the embedded default is loopback only).
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    FIXTURE_HOST=0.0.0.0 \
    FIXTURE_PORT=8000 \
    FIXTURE_DATA_DIR=/data

# The same install as the README, as root into the image's site-packages, with every
# dependency pinned by constraints.txt (the lock file: `make constraints` regenerates it) so
# that two builds of one commit get the same packages.
WORKDIR /src
COPY pyproject.toml README.md constraints.txt ./
COPY fixture_core ./fixture_core
COPY service ./service
RUN pip install . --constraint constraints.txt && rm -rf /src

# Run as an unprivileged user that owns only the data volume.
RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin fixture \
    && mkdir -p /data && chown fixture:fixture /data
USER fixture
WORKDIR /home/fixture
# The swap kernels (numba) compiled once now, as this user: site-packages is read-only for
# it, so numba keeps the compiled code in ~/.cache/numba, where every worker then loads it
# (a container on another CPU model compiles once more, into the same writable cache).
RUN python -c "import fixture_core.swapkernel"
VOLUME ["/data"]
EXPOSE 8000

# Liveness through the service's own endpoint; python is the only tool the image is sure of.
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/healthz' % os.environ.get('FIXTURE_PORT', '8000'), timeout=4)"]

# uvicorn via the service's entry point: FIXTURE_HOST, FIXTURE_PORT and the other
# FIXTURE_* settings apply. Exec form, so SIGTERM reaches it and running jobs are re-queued.
CMD ["python", "-m", "service"]
