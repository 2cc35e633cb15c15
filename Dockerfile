# The swarmrt image: every process of a swarm (router, robots, supervisor, world server, dashboard), see compose.yaml.
# BASE is any Debian-like image with Python 3.11 and its venv module: python:3.11-slim from a registry, or one
# built from Debian packages where no registry can be reached (debootstrap, see tests/test_compose_live.py).
ARG BASE=python:3.11-slim
FROM ${BASE}
# a CA bundle for pip, where a proxy re-signs TLS (unset: pip's own bundle)
ARG PIP_CERT

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/swarmrt/bin:$PATH

WORKDIR /app

# the project: its metadata first, then the packages (robots/ brings the specs; swarmrt/ the substrate profiles and fault scenarios)
COPY pyproject.toml README.md ./
COPY swarmrt ./swarmrt
COPY robots ./robots
COPY world ./world
RUN python3 -m venv /opt/swarmrt && pip install . && swarmrt --help > /dev/null

# the compose file's runs volume; relative spec paths (robots/specs/...) resolve against /app
RUN mkdir -p /runs /secrets /specs
VOLUME ["/runs"]

# runs as root so that it can read the swarm key and certificates of the secrets volume (0600 files)
CMD ["swarmrt", "--help"]
