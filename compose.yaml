# A swarm of three robots, a supervisor, the world server and a dashboard, each in its own container,
# all Zenoh clients of one router -- the multi-host setup of `swarmrt up --zenoh-mode client`.
#
#   python -c "import secrets; print(secrets.token_hex(32))" > swarm.key   # the swarm key (keep it secret)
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
# The router is Eclipse's zenohd image; without Docker, `swarmrt router --listen tcp/0.0.0.0:7447` stands in
# for it.  The other services run the commands `swarmrt up --world` runs (see swarmrt/launch.py).

x-swarmrt: &swarmrt
  build: .
  image: swarmrt:latest
  init: true
  stop_signal: SIGINT
  stop_grace_period: 15s
  depends_on:
    - router
  environment:
    SWARMRT_ZENOH_MODE: client
    SWARMRT_ZENOH_CONNECT: tcp/router:7447
    PYTHONUNBUFFERED: "1"
  secrets:
    - swarm_key
  volumes:
    - runs:/runs

services:
  router:
    image: eclipse/zenoh:${ZENOH_VERSION:-1.10.2}
    init: true
    command:
      - --listen
      - tcp/0.0.0.0:7447
      - --no-multicast-scouting
      - --cfg=transport/link/tx/lease:1000
      - --cfg=transport/link/tx/keep_alive:4
    ports:
      - "${SWARMRT_ROUTER_PORT:-7447}:7447"

  world:
    <<: *swarmrt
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
      - --stall-s
      - "60.0"

  robot-0:
    <<: *swarmrt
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
      - --world

  robot-1:
    <<: *swarmrt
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
      - --world

  robot-2:
    <<: *swarmrt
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
      - --world

  dashboard:
    <<: *swarmrt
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
