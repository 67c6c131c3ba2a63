# The two-site session of `gazelink demo`, one container per site half, and a hub for N sites.
# Each sender publishes on its port and answers clock probes on port + 1; each receiver
# subscribes to the other site's sender and writes what its viewer sees into ./gazelink-out.
# Beyond loopback every socket is CURVE-encrypted and admits only trusted keys: each site's key
# and trusted peers live in ./gazelink-config/<site> (README, "A meeting between two machines").
# Exchange invitations once before `up`, e.g.:
#   docker compose run --rm site-a-send gazelink keys invite --site a --address tcp://site-a-send:5551
#   docker compose run --rm site-b-send gazelink keys trust 'gazelink1:a,...'   (and the other way)
# The hub publishes its ports on the host, for sites on other machines (README, "N sites with a
# hub"); its allow-list is ./gazelink-config/hub.
# tests/test_compose.py runs every service's command locally, so this file cannot rot.

x-gazelink: &gazelink
  build: .
  image: gazelink:local

services:
  hub:
    <<: *gazelink
    command: ["gazelink", "hub"]
    ports:
      - "${GAZELINK_HUB_XSUB:-5550}:${GAZELINK_HUB_XSUB:-5550}"  # senders connect here
      - "${GAZELINK_HUB_XPUB:-5560}:${GAZELINK_HUB_XPUB:-5560}"  # receivers connect here
      - "${GAZELINK_HUB_CLOCK:-5570}:${GAZELINK_HUB_CLOCK:-5570}"  # clock probes
    volumes: ["./gazelink-config/hub:/config"]
    environment:
      GAZELINK_PROXY_XSUB: "tcp://*:${GAZELINK_HUB_XSUB:-5550}"
      GAZELINK_PROXY_XPUB: "tcp://*:${GAZELINK_HUB_XPUB:-5560}"
      GAZELINK_HUB_CLOCK: "tcp://*:${GAZELINK_HUB_CLOCK:-5570}"
      GAZELINK_CONFIG_DIR: /config
      GAZELINK_DURATION: "${GAZELINK_DURATION:-0}"

  site-a-send:
    <<: *gazelink
    command: ["gazelink", "send"]
    volumes: ["./gazelink-config/a:/config"]
    environment:
      GAZELINK_CONFIG_DIR: /config
      GAZELINK_SITE: a
      GAZELINK_BIND: "tcp://*:${GAZELINK_A_PORT:-5551}"
      GAZELINK_DURATION: "${GAZELINK_DURATION:-0}"

  site-b-send:
    <<: *gazelink
    command: ["gazelink", "send"]
    volumes: ["./gazelink-config/b:/config"]
    environment:
      GAZELINK_CONFIG_DIR: /config
      GAZELINK_SITE: b
      GAZELINK_BIND: "tcp://*:${GAZELINK_B_PORT:-5561}"
      GAZELINK_DURATION: "${GAZELINK_DURATION:-0}"

  site-a-receive:
    <<: *gazelink
    command: ["gazelink", "receive", "--force"]
    depends_on: [site-b-send]
    volumes: ["./gazelink-out:/out", "./gazelink-config/a:/config"]
    environment:
      GAZELINK_CONFIG_DIR: /config
      GAZELINK_SITE: a
      GAZELINK_PEERS: "b=tcp://site-b-send:${GAZELINK_B_PORT:-5561}"
      GAZELINK_VIDEO: /out/site-a.webm
      GAZELINK_STATS: /out/receive-a.json
      GAZELINK_DURATION: "${GAZELINK_DURATION:-0}"

  site-b-receive:
    <<: *gazelink
    command: ["gazelink", "receive", "--force"]
    depends_on: [site-a-send]
    volumes: ["./gazelink-out:/out", "./gazelink-config/b:/config"]
    environment:
      GAZELINK_CONFIG_DIR: /config
      GAZELINK_SITE: b
      GAZELINK_PEERS: "a=tcp://site-a-send:${GAZELINK_A_PORT:-5551}"
      GAZELINK_VIDEO: /out/site-b.webm
      GAZELINK_STATS: /out/receive-b.json
      GAZELINK_DURATION: "${GAZELINK_DURATION:-0}"
