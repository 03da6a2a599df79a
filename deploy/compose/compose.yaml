# One reach-server per workspace (pick_place, sorting), lgp bench workers against them and the
# Python tools, from the image of deploy/container. Secrets and the query token come from
# ./make-secrets.sh (secrets/ and .env beside this file). Use and what was measured:
# deploy/compose/README.md. Checked against the binaries by
# reach-server/server/tests/deploy_compose.rs.
#
# Every server listens on 0.0.0.0:50051 inside its container, so with TLS and tokens (it refuses
# a non-loopback address without both); its port is published on 127.0.0.1 only. Health is
# reach-probe over TLS (no token needed); the certificate names localhost and the service.

name: rlgp

services:
  reach-pick-place:
    image: ${RLGP_IMAGE:-localhost/rlgp:dev}
    command:
      - --scenario
      - /srv/rlgp/scenarios/pick_place.toml
      - --db
      - /var/lib/reach-server/db
      - --listen
      - 0.0.0.0:50051
      - --tls-cert
      - /run/secrets/tls.crt
      - --tls-key
      - /run/secrets/tls.key
      - --token-file
      - /run/secrets/tokens
    read_only: true
    cap_drop: [ALL]
    security_opt: [no-new-privileges]
    secrets:
      - source: tls_crt
        target: tls.crt
      - source: tls_key
        target: tls.key
      - source: tokens
        target: tokens
      - source: ca
        target: ca.pem
    volumes:
      - db-pick-place:/var/lib/reach-server
    ports:
      - 127.0.0.1:50061:50051
    networks: [rlgp]
    healthcheck:
      test:
        - CMD
        - /usr/local/bin/reach-probe
        - --addr
        - https://localhost:50051
        - --tls-ca
        - /run/secrets/ca.pem
        - --timeout
        - "5"
      interval: 10s
      timeout: 8s
      retries: 3
      start_period: 120s
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: on-failure

  reach-sorting:
    image: ${RLGP_IMAGE:-localhost/rlgp:dev}
    command:
      - --scenario
      - /srv/rlgp/scenarios/sorting.toml
      - --db
      - /var/lib/reach-server/db
      - --listen
      - 0.0.0.0:50051
      - --tls-cert
      - /run/secrets/tls.crt
      - --tls-key
      - /run/secrets/tls.key
      - --token-file
      - /run/secrets/tokens
    read_only: true
    cap_drop: [ALL]
    security_opt: [no-new-privileges]
    secrets:
      - source: tls_crt
        target: tls.crt
      - source: tls_key
        target: tls.key
      - source: tokens
        target: tokens
      - source: ca
        target: ca.pem
    volumes:
      - db-sorting:/var/lib/reach-server
    ports:
      - 127.0.0.1:50062:50051
    networks: [rlgp]
    healthcheck:
      test:
        - CMD
        - /usr/local/bin/reach-probe
        - --addr
        - https://localhost:50051
        - --tls-ca
        - /run/secrets/ca.pem
        - --timeout
        - "5"
      interval: 10s
      timeout: 8s
      retries: 3
      start_period: 120s
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: on-failure

  # Bench workers: each a share of the seeds (--first-seed, --runs) of one workspace, over its
  # server (so all of them fill and use the one solution library), results on a named volume.
  bench-pick-place-1:
    image: ${RLGP_IMAGE:-localhost/rlgp:dev}
    entrypoint: [/usr/local/bin/lgp]
    command:
      - bench
      - --scenario
      - /srv/rlgp/scenarios/pick_place.toml
      - --server
      - https://reach-pick-place:50051
      - --modes
      - rlgp
      - --first-seed
      - "1"
      - --runs
      - "10"
      - --out
      - /var/lib/lgp/pick_place-1
    environment:
      RLGP_TLS_CA: /run/secrets/ca.pem
      RLGP_TOKEN: ${RLGP_QUERY_TOKEN:?run ./make-secrets.sh first (it writes .env)}
    read_only: true
    cap_drop: [ALL]
    security_opt: [no-new-privileges]
    secrets:
      - source: ca
        target: ca.pem
    volumes:
      - bench-results:/var/lib/lgp
    networks: [rlgp]
    # The image's HEALTHCHECK probes a server; this service is a client.
    healthcheck:
      disable: true
    depends_on:
      reach-pick-place:
        condition: service_healthy
    restart: "no"

  bench-pick-place-2:
    image: ${RLGP_IMAGE:-localhost/rlgp:dev}
    entrypoint: [/usr/local/bin/lgp]
    command:
      - bench
      - --scenario
      - /srv/rlgp/scenarios/pick_place.toml
      - --server
      - https://reach-pick-place:50051
      - --modes
      - rlgp
      - --first-seed
      - "11"
      - --runs
      - "10"
      - --out
      - /var/lib/lgp/pick_place-2
    environment:
      RLGP_TLS_CA: /run/secrets/ca.pem
      RLGP_TOKEN: ${RLGP_QUERY_TOKEN:?run ./make-secrets.sh first (it writes .env)}
    read_only: true
    cap_drop: [ALL]
    security_opt: [no-new-privileges]
    secrets:
      - source: ca
        target: ca.pem
    volumes:
      - bench-results:/var/lib/lgp
    networks: [rlgp]
    # The image's HEALTHCHECK probes a server; this service is a client.
    healthcheck:
      disable: true
    depends_on:
      reach-pick-place:
        condition: service_healthy
    restart: "no"

  bench-sorting:
    image: ${RLGP_IMAGE:-localhost/rlgp:dev}
    entrypoint: [/usr/local/bin/lgp]
    command:
      - bench
      - --scenario
      - /srv/rlgp/scenarios/sorting.toml
      - --server
      - https://reach-sorting:50051
      - --modes
      - rlgp
      - --first-seed
      - "1"
      - --runs
      - "10"
      - --out
      - /var/lib/lgp/sorting
    environment:
      RLGP_TLS_CA: /run/secrets/ca.pem
      RLGP_TOKEN: ${RLGP_QUERY_TOKEN:?run ./make-secrets.sh first (it writes .env)}
    read_only: true
    cap_drop: [ALL]
    security_opt: [no-new-privileges]
    secrets:
      - source: ca
        target: ca.pem
    volumes:
      - bench-results:/var/lib/lgp
    networks: [rlgp]
    # The image's HEALTHCHECK probes a server; this service is a client.
    healthcheck:
      disable: true
    depends_on:
      reach-sorting:
        condition: service_healthy
    restart: "no"

  # The Python client's tools (python/): statistics by default; any `python -m rlgp` command with
  # `podman-compose run --rm tools COMMAND...` (plot-graph calls GetGraph: give it the admin
  # token with -e RLGP_TOKEN=...; README.md).
  tools:
    image: ${RLGP_TOOLS_IMAGE:-localhost/rlgp-tools:dev}
    build:
      context: ../../python
      dockerfile: ../deploy/compose/Containerfile.tools
    command:
      - stats
      - --server
      - https://reach-sorting:50051
    environment:
      RLGP_TLS_CA: /run/secrets/ca.pem
      RLGP_TOKEN: ${RLGP_QUERY_TOKEN:?run ./make-secrets.sh first (it writes .env)}
      MPLCONFIGDIR: /tmp
    read_only: true
    cap_drop: [ALL]
    security_opt: [no-new-privileges]
    secrets:
      - source: ca
        target: ca.pem
    volumes:
      - bench-results:/var/lib/lgp
    networks: [rlgp]
    # The image's HEALTHCHECK probes a server; this service is a client.
    healthcheck:
      disable: true
    depends_on:
      reach-pick-place:
        condition: service_healthy
      reach-sorting:
        condition: service_healthy
    restart: "no"

networks:
  rlgp: {}

volumes:
  db-pick-place: {}
  db-sorting: {}
  bench-results: {}

secrets:
  tls_crt:
    file: ./secrets/tls.crt
  tls_key:
    file: ./secrets/tls.key
  tokens:
    file: ./secrets/tokens
  ca:
    file: ./secrets/ca.pem
