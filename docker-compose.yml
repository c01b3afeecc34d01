# Rehap on one host: a Zenoh router, one gateway per device, the webapp.
# deploy/README.md is the guide (secrets, certificates, adding a device).
#
#   deploy/make-secrets.sh                       # once: the Zenoh credentials
#   docker compose --profile sim up -d --build   # router + webapp + rehap-sim and its gateway
#   docker compose --profile due up -d --build   # router + webapp + the real Due(s)
#   docker compose run --rm -T webapp rehap users add admin --role admin --password-stdin
#   # console: http://127.0.0.1:8080/
#
# Network (DESIGN §10): services talk on the compose network `rehap`; they
# listen on their container's interfaces there (the one place 0.0.0.0 is
# used), and a port reaches the host only on 127.0.0.1. Every Zenoh config
# has multicast scouting and gossip off and names its endpoints
# (deploy/zenoh/). tests/deploy/test_compose.py checks all of this.
name: rehap

# What every Rehap service shares: the image (deploy/docker/Dockerfile, the
# same install steps as `make run`), the Zenoh client config, the network.
x-rehap: &rehap
  image: rehap:local
  build:
    context: .
    dockerfile: deploy/docker/Dockerfile
  init: true
  restart: unless-stopped
  networks: [rehap]
  configs:
    - source: zenoh-client
      target: /etc/rehap/zenoh-client.json5

services:
  # The Zenoh router, zenohd 1.10.2 (the eclipse-zenoh version in
  # constraints.txt): user/password authentication and access control
  # (deploy/zenoh/router.json5: only the webapp may send commands).
  zenoh:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    init: true
    restart: unless-stopped
    networks: [rehap]
    configs:
      - source: zenoh-router
        target: /etc/zenoh/router.json5
    secrets: [zenoh_users]
    ports:
      - "127.0.0.1:7447:7447"   # `rehap monitor --connect tcp/127.0.0.1:7447 --zenoh-user monitor` on the host

  webapp:
    <<: *rehap
    command: ["rehap", "web", "--host", "0.0.0.0", "--port", "8080", "--data-dir", "/var/lib/rehap",
              "--zenoh-config", "/etc/rehap/zenoh-client.json5", "--zenoh-user", "webapp"]
    environment:
      REHAP_ZENOH_PASSWORD_FILE: /run/secrets/zenoh_webapp
    secrets: [zenoh_webapp]
    volumes:
      - webapp-data:/var/lib/rehap   # the database (SQLite, WAL)
    ports:
      - "127.0.0.1:8080:8080"        # a clinic puts a TLS reverse proxy in front (deploy/README.md)
    depends_on: [zenoh]

  # ---- one gateway per device (profile `due`) -------------------------------
  # To add a device: copy this service, then change the service name, the
  # device id, the host device, the Zenoh user (a line in the credentials file
  # and its name in router.json5's `gateways` subject), the secret and the
  # volume. deploy/README.md, "Adding a device".
  gateway-rig-1:
    <<: *rehap
    profiles: [due]
    command: ["rehap", "gateway", "--serial", "/dev/rehap-due", "--device-id", "rig-1",
              "--db", "/var/lib/rehap/gateway-rig-1.sqlite3",
              "--zenoh-config", "/etc/rehap/zenoh-client.json5", "--zenoh-user", "gateway-rig-1"]
    devices:
      # the Due's native USB port on the host: /dev/serial/by-id/usb-Arduino..., or
      # the udev symlink deploy/udev/99-rehap-due.rules makes
      - "${REHAP_RIG_1_DEVICE:-/dev/rehap-due-SERIAL}:/dev/rehap-due"
    environment:
      REHAP_SERIAL_DEVICE: /dev/rehap-due
      REHAP_ZENOH_PASSWORD_FILE: /run/secrets/zenoh_gateway_rig_1
    secrets: [zenoh_gateway_rig_1]
    volumes:
      - gateway-rig-1-data:/var/lib/rehap   # the recording (history survives restarts)
    depends_on: [zenoh]

  # ---- profile `sim`: rehap-sim instead of a Due -------------------------------
  sim:
    <<: *rehap
    profiles: [sim]
    command: ["rehap", "sim", "--tcp", "0.0.0.0:5555"]   # reachable on the compose network only

  gateway-sim1:
    <<: *rehap
    profiles: [sim]
    command: ["rehap", "gateway", "--serial", "socket://sim:5555", "--device-id", "sim1",
              "--db", "/var/lib/rehap/gateway-sim1.sqlite3",
              "--zenoh-config", "/etc/rehap/zenoh-client.json5", "--zenoh-user", "gateway-sim1"]
    environment:
      REHAP_ZENOH_PASSWORD_FILE: /run/secrets/zenoh_gateway_sim1
    secrets: [zenoh_gateway_sim1]
    volumes:
      - gateway-sim1-data:/var/lib/rehap
    depends_on: [zenoh, sim]

networks:
  rehap: {}

volumes:
  webapp-data: {}
  gateway-rig-1-data: {}
  gateway-sim1-data: {}

configs:
  zenoh-router:
    file: deploy/zenoh/router.json5
  zenoh-client:
    file: deploy/zenoh/client.json5

# Made by deploy/make-secrets.sh in deploy/secrets/ (never committed).
secrets:
  zenoh_users:
    file: deploy/secrets/zenoh-users.txt
  zenoh_webapp:
    file: deploy/secrets/webapp.password
  zenoh_gateway_rig_1:
    file: deploy/secrets/gateway-rig-1.password
  zenoh_gateway_sim1:
    file: deploy/secrets/gateway-sim1.password
