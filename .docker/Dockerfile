# One image for both services (docker-compose.yml picks the command).
# Runtime dependencies only (pyproject's [project.dependencies] at requirements.lock's versions, and
# mediapipe as the Makefile installs it; the browser viewer's npm packages from their lockfile): no test,
# browser or pyvista packages. Set-up goes through the same Makefile as a developer's machine; only the
# tracker's bundle is fetched.

# The viewer page's packages (`serve --web`: three.js, nats.ws), as `make setup` installs them: npm ci checks
# each against package-lock.json's sha512. Dev dependencies (the tests' glTF validator) are left out, and
# node and npm stay in this stage: the page runs them in the browser, the server only serves the files.
FROM debian:bookworm-slim AS web-deps
RUN apt-get update \
 && apt-get install -y --no-install-recommends npm ca-certificates \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /web
COPY synthesizer/web/package.json synthesizer/web/package-lock.json ./
RUN npm ci --omit=dev --ignore-scripts --no-audit --no-fund --loglevel=error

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
# The synthesizer's face, built once into .cache/ (synthesizer/face_cache.py): every container starts
# with it, and no render worker imports the build's libraries.
RUN .venv/bin/python -c "from synthesizer.face_model import default_face_model; default_face_model()"
COPY --from=web-deps /web/node_modules synthesizer/web/node_modules
ENV PATH=/app/.venv/bin:$PATH PYTHONUNBUFFERED=1
