# ninebyte: the analyzer (camera in) streams 9-byte frames to the synthesizer (video out).
# Both services run from one image built from this repository (.docker/Dockerfile).
# Configuration is by NINEBYTE_* environment variables (see README), flags override them.
# The synthesizer listens beyond loopback inside its container, so it requires the shared token
# (out/ninebyte.token, made once: see README, Deployment); both services read it as a secret.

x-image: &image
  build:
    context: .
    dockerfile: .docker/Dockerfile
  image: ninebyte:latest

services:
  synthesizer:
    <<: *image
    command: ["python", "-m", "synthesizer", "serve"]
    environment:
      NINEBYTE_LISTEN: "0.0.0.0:9999"   # inside the container; the host maps the port below
      NINEBYTE_OUT: /data/sessions
      NINEBYTE_PREVIEW: "0.0.0.0:8080"  # beyond loopback: the page asks for the token (any user name)
      NINEBYTE_TOKEN_FILE: /run/secrets/ninebyte_token
    secrets:
      - ninebyte_token
    ports:
      - "127.0.0.1:9999:9999"           # the 9-byte stream
      - "127.0.0.1:8080:8080"           # the live preview page
    volumes:
      - ./out/sessions:/data/sessions
    restart: unless-stopped

  analyzer:
    <<: *image
    command: ["python", "-m", "analyzer"]
    environment:
      NINEBYTE_SOURCE: /dev/video0
      NINEBYTE_CONNECT: "synthesizer:9999"  # the synthesizer service, by name
      NINEBYTE_RECORD: /data/recordings/session.nb
      NINEBYTE_TOKEN_FILE: /run/secrets/ninebyte_token
    secrets:
      - ninebyte_token
    devices:
      - /dev/video0:/dev/video0
    volumes:
      - ./out/recordings:/data/recordings
    depends_on:
      - synthesizer
    restart: unless-stopped

secrets:
  ninebyte_token:
    file: ./out/ninebyte.token
