# One image for both services (docker-compose.yml picks the command).
# Set-up goes through the same Makefile targets as a developer's machine.
FROM python:3.11-slim-bookworm
RUN apt-get update \
 && apt-get install -y --no-install-recommends make libegl1 libgl1 libgles2 libgl1-mesa-dri \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY requirements.lock pyproject.toml Makefile README.md ./
COPY protocol protocol
COPY analyzer analyzer
COPY synthesizer synthesizer
COPY lab lab
RUN make venv assets PYTHON=python3
ENV PATH=/app/.venv/bin:$PATH PYTHONUNBUFFERED=1
