# A swarm of three robots, a supervisor, the world server and a dashboard, each in its own container, all
# Zenoh clients of one router -- the multi-host setup of `swarmrt up --zenoh-mode client` -- over mutual TLS:
# the router admits only clients whose certificate the swarm's CA signed.
#
#   docker-compose up --build -d            # the router, the world, the supervisor and the robots
#   docker-compose run --rm dashboard       # the live dashboard (Ctrl-C quits)
#   docker-compose logs -f supervisor       # its verdicts
#   swarmrt inject --compose compose.yaml kill 1      # crash robot 1 (and `restart 1`, `stop 1`, `cont 1`)
#   docker-compose down                     # stops everything with SIGINT; the report is in the `runs` volume
#   docker-compose down -v                  # ... and forgets the run, the swarm key and the certificates
#
# The `init` service makes what is missing in the `secrets` volume before anything else starts: the swarm key
# (swarm.key) and, with `swarmrt certs`, the CA and one certificate per service (certs/). To bring your own,
# put them in that volume (or mount a directory of yours at /secrets in an override file).
#
# Settings: the `.env` file next to this file (docker-compose reads it; the environment overrides it) holds the
# swarm's size, its design and the rest, in one place. Your own design: put it in the directory SWARMRT_SPECS
# (mounted read-only at /specs) and name it SWARMRT_SPEC=/specs/yours.yaml. A swarm of another size runs
# `swarmrt up --robots K` (one machine) or a copy of this file with one robot-N service per robot.
#
# The router publishes its port on the host's loopback only (SWARMRT_ROUTER_HOST=0.0.0.0 opens it to other
# hosts); a process outside Docker joins with a certificate of its own (`swarmrt certs --out DIR --hosts NAME`
# with the volume's CA) and SWARMRT_ZENOH_CONNECT=tls/localhost:7447. Each container runs with nofile and nproc
# limits set (some engines' defaults exceed what a host allows).

x-limits: &limits
  nofile: {soft: 20000, hard: 20000}
  nproc: {soft: 4096, hard: 4096}

x-swarmrt: &swarmrt
  build: .
  image: swarmrt:latest
  init: true
  stop_signal: SIGINT
  stop_grace_period: 15s
  ulimits: *limits
  depends_on:
    init:
      condition: service_completed_successfully
    router:
      condition: service_healthy
  environment: &swarmrt-env
    SWARMRT_ZENOH_MODE: client
    SWARMRT_ZENOH_CONNECT: tls/router:7447
    SWARMRT_ZENOH_TLS_ROOT_CA: /secrets/certs/ca.crt
    SWARMRT_ZENOH_TLS_MTLS: "1"
    PYTHONUNBUFFERED: "1"
  volumes:
    - ${SWARMRT_RUNS:-runs}:/runs
    - secrets:/secrets:ro
    - ${SWARMRT_SPECS:-./robots/specs}:/specs:ro

services:
  init:
    build: .
    image: swarmrt:latest
    ulimits: *limits
    volumes:
      - secrets:/secrets
    command:
      - sh
      - -ec
      - |
        umask 077
        mkdir -p /secrets/certs
        if [ ! -s /secrets/swarm.key ]; then
          python -c 'import secrets; print(secrets.token_hex(32))' > /secrets/swarm.key.tmp
          mv /secrets/swarm.key.tmp /secrets/swarm.key
          echo "init: made the swarm key /secrets/swarm.key"
        fi
        hosts=router,world,supervisor,robot-0,robot-1,robot-2,dashboard
        for host in $$(echo $$hosts | tr , ' '); do
          [ -s /secrets/certs/$$host.crt ] && [ -s /secrets/certs/$$host.key ] || missing="$$missing $$host"
        done
        if [ -n "$$missing" ] || [ ! -s /secrets/certs/ca.crt ]; then
          swarmrt certs --out /secrets/certs --hosts $$hosts
          echo "init: made the certificates in /secrets/certs (missing:$$missing)"
        fi
        echo "init: the secrets volume is ready"

  router:
    image: swarmrt:latest
    init: true
    stop_signal: SIGINT
    ulimits: *limits
    depends_on:
      init:
        condition: service_completed_successfully
    command:
      - swarmrt
      - router
      - --listen
      - tls/0.0.0.0:7447
      - --tls-cert
      - /secrets/certs/router.crt
      - --tls-key
      - /secrets/certs/router.key
      - --tls-root-ca
      - /secrets/certs/ca.crt
      - --mtls
    volumes:
      - secrets:/secrets:ro
    ports:
      - "${SWARMRT_ROUTER_HOST:-127.0.0.1}:${SWARMRT_ROUTER_PORT:-7447}:7447"
    healthcheck:  # healthy once it accepts connections
      test: ["CMD-SHELL", "python -c \"import socket; socket.create_connection(('127.0.0.1', 7447), 2).close()\""]
      interval: 2s
      timeout: 3s
      retries: 30
      start_period: 2s

  world:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /secrets/certs/world.crt
      SWARMRT_ZENOH_TLS_KEY: /secrets/certs/world.key
    command:
      - python
      - -m
      - world
      - --robots
      - ${SWARMRT_ROBOTS:-3}
      - --substrate
      - ${SWARMRT_SUBSTRATE:-physical}
      - --seed
      - ${SWARMRT_SEED:-1}
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /secrets/swarm.key
      - --run-dir
      - /runs/${SWARMRT_SWARM:-compose}

  supervisor:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /secrets/certs/supervisor.crt
      SWARMRT_ZENOH_TLS_KEY: /secrets/certs/supervisor.key
    command:
      - swarmrt
      - supervise
      - --spec
      - ${SWARMRT_SPEC:-robots/specs/paper_corrected.yaml}
      - --robots
      - ${SWARMRT_ROBOTS:-3}
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /secrets/swarm.key
      - --run-dir
      - /runs/${SWARMRT_SWARM:-compose}
      - --window-ms
      - "5.0"
      - --hold-ms
      - "2000.0"
      - --stall-s
      - "60.0"
    healthcheck:  # healthy once it records (it has its settings and its session)
      test: ["CMD", "test", "-s", "/runs/${SWARMRT_SWARM:-compose}/supervisor.mcap"]
      interval: 2s
      timeout: 3s
      retries: 30

  robot-0:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /secrets/certs/robot-0.crt
      SWARMRT_ZENOH_TLS_KEY: /secrets/certs/robot-0.key
    command:
      - python
      - -m
      - robots
      - --id
      - "0"
      - --spec
      - ${SWARMRT_SPEC:-robots/specs/paper_corrected.yaml}
      - --robots
      - ${SWARMRT_ROBOTS:-3}
      - --substrate
      - ${SWARMRT_SUBSTRATE:-physical}
      - --seed
      - ${SWARMRT_SEED:-1}
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /secrets/swarm.key
      - --run-dir
      - /runs/${SWARMRT_SWARM:-compose}
      - --variant
      - ${SWARMRT_VARIANT:-correct}
      - --start-at
      - ${SWARMRT_START_AT:-0}
      - --await-supervisor
      - "30.0"
      - --world
    healthcheck:  # healthy once it records (it has its settings, its session and its durable record)
      test: ["CMD", "test", "-s", "/runs/${SWARMRT_SWARM:-compose}/robot-0.mcap"]
      interval: 2s
      timeout: 3s
      retries: 30

  robot-1:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /secrets/certs/robot-1.crt
      SWARMRT_ZENOH_TLS_KEY: /secrets/certs/robot-1.key
    command:
      - python
      - -m
      - robots
      - --id
      - "1"
      - --spec
      - ${SWARMRT_SPEC:-robots/specs/paper_corrected.yaml}
      - --robots
      - ${SWARMRT_ROBOTS:-3}
      - --substrate
      - ${SWARMRT_SUBSTRATE:-physical}
      - --seed
      - ${SWARMRT_SEED:-1}
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /secrets/swarm.key
      - --run-dir
      - /runs/${SWARMRT_SWARM:-compose}
      - --variant
      - ${SWARMRT_VARIANT:-correct}
      - --start-at
      - ${SWARMRT_START_AT:-0}
      - --await-supervisor
      - "30.0"
      - --world
    healthcheck:  # healthy once it records (it has its settings, its session and its durable record)
      test: ["CMD", "test", "-s", "/runs/${SWARMRT_SWARM:-compose}/robot-1.mcap"]
      interval: 2s
      timeout: 3s
      retries: 30

  robot-2:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /secrets/certs/robot-2.crt
      SWARMRT_ZENOH_TLS_KEY: /secrets/certs/robot-2.key
    command:
      - python
      - -m
      - robots
      - --id
      - "2"
      - --spec
      - ${SWARMRT_SPEC:-robots/specs/paper_corrected.yaml}
      - --robots
      - ${SWARMRT_ROBOTS:-3}
      - --substrate
      - ${SWARMRT_SUBSTRATE:-physical}
      - --seed
      - ${SWARMRT_SEED:-1}
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /secrets/swarm.key
      - --run-dir
      - /runs/${SWARMRT_SWARM:-compose}
      - --variant
      - ${SWARMRT_VARIANT:-correct}
      - --start-at
      - ${SWARMRT_START_AT:-0}
      - --await-supervisor
      - "30.0"
      - --world
    healthcheck:  # healthy once it records (it has its settings, its session and its durable record)
      test: ["CMD", "test", "-s", "/runs/${SWARMRT_SWARM:-compose}/robot-2.mcap"]
      interval: 2s
      timeout: 3s
      retries: 30

  dashboard:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /secrets/certs/dashboard.crt
      SWARMRT_ZENOH_TLS_KEY: /secrets/certs/dashboard.key
    tty: true
    stdin_open: true
    profiles: [tools]  # started by `docker-compose run --rm dashboard`, not by `up`
    command:
      - swarmrt
      - dash
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /secrets/swarm.key
      - --spec
      - ${SWARMRT_SPEC:-robots/specs/paper_corrected.yaml}
      - --robots
      - ${SWARMRT_ROBOTS:-3}

volumes:
  runs:
  secrets:
