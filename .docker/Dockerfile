# One image for both services (docker-compose.yml picks the command).
# Runtime dependencies only (pyproject's [project.dependencies] at requirements.lock's versions, and
# mediapipe as the Makefile installs it): no test, browser or pyvista packages. Set-up goes through
# the same Makefile as a developer's machine; only the tracker's bundle is fetched.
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
RUN make runtime-venv PYTHON=python3 && .venv/bin/python -m lab.assets fetch face_landmarker.task
ENV PATH=/app/.venv/bin:$PATH PYTHONUNBUFFERED=1
