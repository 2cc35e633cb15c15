# The swarmrt image: every process of a swarm (robots, supervisor, world server, dashboard), see compose.yaml.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# the project: its metadata first, then the packages (robots/ brings the specs; swarmrt/ the substrate profiles and fault scenarios)
COPY pyproject.toml README.md ./
COPY swarmrt ./swarmrt
COPY robots ./robots
COPY world ./world
RUN pip install . && swarmrt --help > /dev/null

# the compose file's runs volume; relative spec paths (robots/specs/...) resolve against /app
RUN mkdir -p /runs
VOLUME ["/runs"]

# runs as root so that it can read the swarm key bind-mounted from the host (a 0600 file of the host's user)
CMD ["swarmrt", "--help"]
