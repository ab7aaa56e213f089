# surgkb: the reasoning service and the simulation worker that drives it over HTTP.
#   docker compose -p surgkb -f docker/compose.yml up --build
# The service is published on the host's loopback only (127.0.0.1:8000).

services:
  service:
    build:
      context: ..
      dockerfile: docker/Dockerfile.service
    image: surgkb-service:0.1.0
    environment:
      SURGKB_BACKENDS: ${SURGKB_BACKENDS:-asp,owl}
      SURGKB_DECISION_TIMEOUT: ${SURGKB_DECISION_TIMEOUT:-2}
      SURGKB_TOKEN: ${SURGKB_TOKEN:-}
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - surgkb-data:/data
    restart: unless-stopped

  worker:
    # The image is built from docker/Dockerfile.worker (the simulation's image).
    build:
      context: ..
      dockerfile: docker/Dockerfile.worker
    image: surgkb-worker:0.1.0
    depends_on:
      service:
        condition: service_healthy
    environment:
      SURGKB_TOKEN: ${SURGKB_TOKEN:-}
    command: ["surgkb", "run", "--backend", "asp", "--service", "http://service:8000", "--out", "/out/run"]
    volumes:
      - surgkb-out:/out

volumes:
  surgkb-data: {}
  surgkb-out: {}
