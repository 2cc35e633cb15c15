# A swarm of three robots, a supervisor, the world server and a dashboard, each in its own container,
# all Zenoh clients of one router -- the multi-host setup of `swarmrt up --zenoh-mode client` -- over mutual
# TLS: the router listens on tls/0.0.0.0:7447 and admits only clients whose certificate the swarm's CA signed.
#
#   python -c "import secrets; print(secrets.token_hex(32))" > swarm.key   # the swarm key (keep it secret)
#   swarmrt certs --out certs --hosts router,world,supervisor,robot-0,robot-1,robot-2,dashboard
#                                  # the CA and one certificate per service, mounted read-only at /certs
#   docker-compose up --build -d router world supervisor robot-0 robot-1 robot-2
#   docker-compose run --rm dashboard                                        # the live dashboard (Ctrl-C quits)
#   docker-compose logs -f supervisor                                        # its verdicts
#   docker-compose down          # stops everything with SIGINT; the report is in the `runs` volume
#   docker-compose down -v       # ... and forgets the run (robots resume from their durable record otherwise)
#
# Settings (environment or an .env file next to this file), with their defaults:
#   SWARMRT_SPEC=robots/specs/paper_corrected.yaml  the robot FSM (a path inside the image, or mount your own)
#   SWARMRT_SUBSTRATE=physical                      simulation (infrared, differential drive) or physical (WiFi, omni)
#   SWARMRT_SEED=1   SWARMRT_SWARM=compose   SWARMRT_VARIANT=correct   SWARMRT_START_AT=0 (ns; 0: at once)
#   SWARMRT_KEY_FILE=./swarm.key   ZENOH_VERSION=1.10.2   SWARMRT_ROUTER_PORT=7447 (published on the host)
#
# The router is Eclipse's zenohd image; without Docker, `swarmrt router --listen tls/0.0.0.0:7447
# --tls-cert certs/router.crt --tls-key certs/router.key --tls-root-ca certs/ca.crt --mtls` stands in for it.
# The other services run the commands `swarmrt up --world` runs (see swarmrt/launch.py); each takes its Zenoh
# settings from SWARMRT_ZENOH_* (client of tls/router:7447, the CA, its own certificate and key, mutual TLS).
# A process outside Docker joins with the same variables, a certificate of its own from `swarmrt certs
# --out certs --hosts <name>` (the CA is kept) and SWARMRT_ZENOH_CONNECT=tls/localhost:7447.

x-swarmrt: &swarmrt
  build: .
  image: swarmrt:latest
  init: true
  stop_signal: SIGINT
  stop_grace_period: 15s
  depends_on:
    - router
  environment: &swarmrt-env
    SWARMRT_ZENOH_MODE: client
    SWARMRT_ZENOH_CONNECT: tls/router:7447
    SWARMRT_ZENOH_TLS_ROOT_CA: /certs/ca.crt
    SWARMRT_ZENOH_TLS_MTLS: "1"
    PYTHONUNBUFFERED: "1"
  secrets:
    - swarm_key
  volumes:
    - runs:/runs
    - ./certs:/certs:ro

services:
  router:
    image: eclipse/zenoh:${ZENOH_VERSION:-1.10.2}
    init: true
    command:
      - --listen
      - tls/0.0.0.0:7447
      - --no-multicast-scouting
      - --cfg=transport/link/tx/lease:1000
      - --cfg=transport/link/tx/keep_alive:4
      - --cfg=transport/link/tls/listen_certificate:"/certs/router.crt"
      - --cfg=transport/link/tls/listen_private_key:"/certs/router.key"
      - --cfg=transport/link/tls/root_ca_certificate:"/certs/ca.crt"
      - --cfg=transport/link/tls/enable_mtls:true
    volumes:
      - ./certs:/certs:ro
    ports:
      - "${SWARMRT_ROUTER_PORT:-7447}:7447"

  world:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /certs/world.crt
      SWARMRT_ZENOH_TLS_KEY: /certs/world.key
    command:
      - python
      - -m
      - world
      - --robots
      - "3"
      - --substrate
      - ${SWARMRT_SUBSTRATE:-physical}
      - --seed
      - ${SWARMRT_SEED:-1}
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /run/secrets/swarm_key
      - --run-dir
      - /runs/${SWARMRT_SWARM:-compose}

  supervisor:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /certs/supervisor.crt
      SWARMRT_ZENOH_TLS_KEY: /certs/supervisor.key
    command:
      - swarmrt
      - supervise
      - --spec
      - ${SWARMRT_SPEC:-robots/specs/paper_corrected.yaml}
      - --robots
      - "3"
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /run/secrets/swarm_key
      - --run-dir
      - /runs/${SWARMRT_SWARM:-compose}
      - --window-ms
      - "5.0"
      - --hold-ms
      - "2000.0"
      - --stall-s
      - "60.0"

  robot-0:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /certs/robot-0.crt
      SWARMRT_ZENOH_TLS_KEY: /certs/robot-0.key
    command:
      - python
      - -m
      - robots
      - --id
      - "0"
      - --spec
      - ${SWARMRT_SPEC:-robots/specs/paper_corrected.yaml}
      - --robots
      - "3"
      - --substrate
      - ${SWARMRT_SUBSTRATE:-physical}
      - --seed
      - ${SWARMRT_SEED:-1}
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /run/secrets/swarm_key
      - --run-dir
      - /runs/${SWARMRT_SWARM:-compose}
      - --variant
      - ${SWARMRT_VARIANT:-correct}
      - --start-at
      - ${SWARMRT_START_AT:-0}
      - --await-supervisor
      - "30.0"
      - --world

  robot-1:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /certs/robot-1.crt
      SWARMRT_ZENOH_TLS_KEY: /certs/robot-1.key
    command:
      - python
      - -m
      - robots
      - --id
      - "1"
      - --spec
      - ${SWARMRT_SPEC:-robots/specs/paper_corrected.yaml}
      - --robots
      - "3"
      - --substrate
      - ${SWARMRT_SUBSTRATE:-physical}
      - --seed
      - ${SWARMRT_SEED:-1}
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /run/secrets/swarm_key
      - --run-dir
      - /runs/${SWARMRT_SWARM:-compose}
      - --variant
      - ${SWARMRT_VARIANT:-correct}
      - --start-at
      - ${SWARMRT_START_AT:-0}
      - --await-supervisor
      - "30.0"
      - --world

  robot-2:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /certs/robot-2.crt
      SWARMRT_ZENOH_TLS_KEY: /certs/robot-2.key
    command:
      - python
      - -m
      - robots
      - --id
      - "2"
      - --spec
      - ${SWARMRT_SPEC:-robots/specs/paper_corrected.yaml}
      - --robots
      - "3"
      - --substrate
      - ${SWARMRT_SUBSTRATE:-physical}
      - --seed
      - ${SWARMRT_SEED:-1}
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /run/secrets/swarm_key
      - --run-dir
      - /runs/${SWARMRT_SWARM:-compose}
      - --variant
      - ${SWARMRT_VARIANT:-correct}
      - --start-at
      - ${SWARMRT_START_AT:-0}
      - --await-supervisor
      - "30.0"
      - --world

  dashboard:
    <<: *swarmrt
    environment:
      <<: *swarmrt-env
      SWARMRT_ZENOH_TLS_CERT: /certs/dashboard.crt
      SWARMRT_ZENOH_TLS_KEY: /certs/dashboard.key
    tty: true
    stdin_open: true
    command:
      - swarmrt
      - dash
      - --swarm
      - ${SWARMRT_SWARM:-compose}
      - --key-file
      - /run/secrets/swarm_key
      - --spec
      - ${SWARMRT_SPEC:-robots/specs/paper_corrected.yaml}
      - --robots
      - "3"

secrets:
  swarm_key:
    file: ${SWARMRT_KEY_FILE:-./swarm.key}

volumes:
  runs:
