# docker compose -f docker/compose.yaml up --build
# Redis (AOF persistence), two planner replicas sharing it, nginx in front on :8080.
# PLANNER_API_KEYS must be set (tenant:sha256-hex,...): `python -m service hash-key --tenant NAME`.

name: traffic-map-planner

x-planner: &planner
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: traffic-map-planner:latest
  restart: unless-stopped
  # Longer than PLANNER_SHUTDOWN_TIMEOUT_S (20 s): requests and streams in progress end
  # before Docker's SIGKILL.
  stop_grace_period: 30s
  environment:
    PLANNER_STORE_URL: redis://redis:6379/0
    PLANNER_HOST: 0.0.0.0
    PLANNER_PORT: "8000"
    PLANNER_API_KEYS: ${PLANNER_API_KEYS:?set PLANNER_API_KEYS to tenant:sha256hex pairs}
    PLANNER_RATE_LIMIT_PER_S: ${PLANNER_RATE_LIMIT_PER_S:-50}
    PLANNER_RATE_LIMIT_BURST: ${PLANNER_RATE_LIMIT_BURST:-100}
  healthcheck:
    test: ["CMD", "python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('PLANNER_PORT', '8000') + '/healthz', timeout=2)"]
    interval: 10s
    timeout: 3s
    retries: 3
    start_period: 30s
  depends_on:
    redis:
      condition: service_healthy

services:
  redis:
    image: redis:7.2-alpine
    # noeviction at maxmemory: a full store refuses writes (507 StoreFull) instead of
    # dropping sessions.
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec", "--save", "60", "1000", "--maxmemory", "${REDIS_MAXMEMORY:-2gb}", "--maxmemory-policy", "noeviction"]
    volumes:
      - redis-data:/data
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 5

  planner-a:
    <<: *planner

  planner-b:
    <<: *planner

  nginx:
    image: nginx:1.27-alpine
    volumes:
      - ./nginx.conf:/etc/nginx/nginx.conf:ro
    ports:
      - "8080:80"
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1/healthz"]
      interval: 10s
      timeout: 3s
      retries: 3
    depends_on:
      planner-a:
        condition: service_healthy
      planner-b:
        condition: service_healthy

volumes:
  redis-data:
