# ninebyte: the analyzer (camera in) publishes its session through a NATS broker; two synthesizers in
# the broker's queue group share the sessions (video out); browsers watch through the broker's WebSocket.
# The ninebyte services run from one image built from this repository (.docker/Dockerfile); the broker
# is the NATS project's own image, configured by .docker/nats.conf.
# Configuration is by NINEBYTE_* environment variables (see README), flags override them.
# The synthesizer listens beyond loopback inside its container, so it requires the shared token
# (out/ninebyte.token, made once: see README, Deployment); both services read it as a secret.

x-image: &image
  build:
    context: .
    dockerfile: .docker/Dockerfile
  image: ninebyte:latest

services:
  nats:
    image: nats:2.9-alpine
    command: ["--config", "/etc/nats/nats.conf"]
    volumes:
      - ./.docker/nats.conf:/etc/nats/nats.conf:ro
    ports:
      - "127.0.0.1:4222:4222"           # analyzers and synthesizers elsewhere
      - "127.0.0.1:9222:9222"           # browsers (the viewer's NATS transport)
    restart: unless-stopped

  synthesizer:
    <<: *image
    command: ["python", "-m", "synthesizer", "serve"]
    environment:
      NINEBYTE_NATS: "nats://nats:4222"  # takes sessions from the broker's queue group
      NINEBYTE_LISTEN: "0.0.0.0:9999"   # and direct TCP sessions too; the host maps the port below
      NINEBYTE_OUT: /data/sessions
      NINEBYTE_PREVIEW: "0.0.0.0:8080"  # beyond loopback: the page asks for the token (any user name)
      NINEBYTE_WEB: "0.0.0.0:8088"      # the browser viewer (the token too): /?nats=ws://HOST:9222 watches through the broker
      NINEBYTE_TOKEN_FILE: /run/secrets/ninebyte_token
      NINEBYTE_NATS_TOKEN_FILE: /run/secrets/ninebyte_token  # the broker's token, should .docker/nats.conf ask for one
    secrets:
      - ninebyte_token
    ports:
      - "127.0.0.1:9999:9999"           # the 9-byte stream, direct
      - "127.0.0.1:8080:8080"           # the live preview page
      - "127.0.0.1:8088:8088"           # the browser viewer
    volumes:
      - ./out/sessions:/data/sessions
    depends_on:
      - nats
    restart: unless-stopped

  synthesizer-2:
    <<: *image
    command: ["python", "-m", "synthesizer", "serve"]
    environment:
      NINEBYTE_NATS: "nats://nats:4222"  # the same queue group: each session is rendered by one of the two
      NINEBYTE_OUT: /data/sessions      # one folder for both: a session's files are named by its unique id
      NINEBYTE_NATS_TOKEN_FILE: /run/secrets/ninebyte_token
    secrets:
      - ninebyte_token
    volumes:
      - ./out/sessions:/data/sessions
    depends_on:
      - nats
    restart: unless-stopped

  analyzer:
    <<: *image
    command: ["python", "-m", "analyzer"]
    environment:
      NINEBYTE_SOURCE: /dev/video0
      NINEBYTE_PUBLISH: "nats://nats:4222"  # the broker service, by name
      NINEBYTE_RECORD: /data/recordings/session.nb
      NINEBYTE_TOKEN_FILE: /run/secrets/ninebyte_token
    secrets:
      - ninebyte_token
    devices:
      - /dev/video0:/dev/video0
    volumes:
      - ./out/recordings:/data/recordings
    depends_on:
      - nats
    restart: unless-stopped

secrets:
  ninebyte_token:
    file: ./out/ninebyte.token
