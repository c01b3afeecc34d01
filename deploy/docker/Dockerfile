# syntax=docker/dockerfile:1
# One image for every Rehap service: `rehap gateway`, `rehap web`, `rehap sim`
# (docker-compose.yml picks the command). Built from the repository root:
#   docker compose build          (or: docker build -f deploy/docker/Dockerfile .)
#
# The build stage installs exactly what `make run` and `make test` install, by
# running the project's own steps, not a copy of them:
#   tools/system-deps.sh   the Debian package list (the same script `make` runs)
#   make sim               the venv: pip install -c constraints.txt
#                          -r requirements-dev.txt -e routines -e gateway -e webapp,
#                          then rehap-sim built with CMake (the Makefile's rules)
# tests/deploy/test_compose.py checks that this stays so.
#
# The runtime stage keeps only what runs: the venv, the packages' sources (the
# venv's installs are editable) and the rehap-sim binary, on the same Debian
# (bookworm, python 3.11) with its python3 interpreter, the venv's base.

FROM debian:bookworm AS build
WORKDIR /opt/rehap
COPY tools/system-deps.sh tools/system-deps.sh
RUN bash tools/system-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN make sim PYTHON=/usr/bin/python3

FROM debian:bookworm-slim
# python3: the interpreter the build stage's venv was made with (/usr/bin/python3.11).
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends python3 \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --user-group --home-dir /var/lib/rehap --shell /usr/sbin/nologin rehap \
 && install -d -o rehap -g rehap -m 0750 /var/lib/rehap
WORKDIR /opt/rehap
COPY --from=build /opt/rehap/.venv .venv
COPY --from=build /opt/rehap/routines routines
COPY --from=build /opt/rehap/gateway gateway
COPY --from=build /opt/rehap/webapp webapp
COPY --from=build /opt/rehap/build/device/rehap-sim build/device/rehap-sim
COPY deploy/docker/entrypoint.sh /usr/local/bin/rehap-entrypoint
ENV PATH=/opt/rehap/.venv/bin:$PATH \
    XDG_STATE_HOME=/var/lib \
    PYTHONUNBUFFERED=1
RUN rehap --help >/dev/null && rehap sim --help >/dev/null
ENTRYPOINT ["rehap-entrypoint"]
CMD ["rehap", "--help"]
