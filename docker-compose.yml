# The two-site session of `gazelink demo`, one container per site half.
# Each sender publishes on its port and answers clock probes on port + 1; each receiver
# subscribes to the other site's sender and writes what its viewer sees into ./gazelink-out.
# tests/test_compose.py runs every service's command locally, so this file cannot rot.

x-gazelink: &gazelink
  build: .
  image: gazelink:local

services:
  site-a-send:
    <<: *gazelink
    command: ["gazelink", "send"]
    environment:
      GAZELINK_SITE: a
      GAZELINK_BIND: "tcp://*:${GAZELINK_A_PORT:-5551}"
      GAZELINK_DURATION: "${GAZELINK_DURATION:-0}"

  site-b-send:
    <<: *gazelink
    command: ["gazelink", "send"]
    environment:
      GAZELINK_SITE: b
      GAZELINK_BIND: "tcp://*:${GAZELINK_B_PORT:-5561}"
      GAZELINK_DURATION: "${GAZELINK_DURATION:-0}"

  site-a-receive:
    <<: *gazelink
    command: ["gazelink", "receive", "--force"]
    depends_on: [site-b-send]
    volumes: ["./gazelink-out:/out"]
    environment:
      GAZELINK_SITE: a
      GAZELINK_PEERS: "b=tcp://site-b-send:${GAZELINK_B_PORT:-5561}"
      GAZELINK_VIDEO: /out/site-a.webm
      GAZELINK_STATS: /out/receive-a.json
      GAZELINK_DURATION: "${GAZELINK_DURATION:-0}"

  site-b-receive:
    <<: *gazelink
    command: ["gazelink", "receive", "--force"]
    depends_on: [site-a-send]
    volumes: ["./gazelink-out:/out"]
    environment:
      GAZELINK_SITE: b
      GAZELINK_PEERS: "a=tcp://site-a-send:${GAZELINK_A_PORT:-5551}"
      GAZELINK_VIDEO: /out/site-b.webm
      GAZELINK_STATS: /out/receive-b.json
      GAZELINK_DURATION: "${GAZELINK_DURATION:-0}"
