# syntax=docker/dockerfile:1
# Build from the repository root:  docker build -f docker/Dockerfile -t traffic-map-planner .

FROM python:3.11-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY planner_core ./planner_core
COPY service ./service
RUN python -m venv /opt/venv \
    && /opt/venv/bin/pip install --no-cache-dir .

FROM python:3.11-slim-bookworm AS runtime
LABEL org.opencontainers.image.title="traffic-map-planner" \
      org.opencontainers.image.description="Neural-dynamics trajectory planning as an HTTP/WebSocket service"
# Configuration comes only from the environment (PLANNER_*); no key or URL is baked in.
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    NUMBA_CACHE_DIR=/opt/numba-cache \
    PLANNER_HOST=0.0.0.0 \
    PLANNER_PORT=8000
RUN groupadd --system --gid 10001 planner \
    && useradd --system --uid 10001 --gid planner --no-create-home --shell /usr/sbin/nologin planner
COPY --from=build /opt/venv /opt/venv
RUN install -d -o 10001 -g 10001 /opt/numba-cache
WORKDIR /tmp
USER 10001:10001
# Compile the planner's kernels into the image (~2 min): a new container would otherwise
# compile them on its first plans, 15-30 s each. On a host whose CPU differs from the build's,
# numba misses this cache and recompiles (in the background at start-up, see
# PLANNER_WARM_UP) into the same directory, which is why the user owns it.
RUN python -m planner_core warmup
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('PLANNER_PORT', '8000') + '/healthz', timeout=2)"]
ENTRYPOINT ["python", "-m", "service"]
