#!/usr/bin/env bash
# `make run`: starts everything Rehap has so far on its embedded defaults
# and says where to look. Services (simulator, gateway, webapp) join here as
# they are built; today the system is the routine language and its tools.
set -euo pipefail
cd "$(dirname "$0")/.."
rehap=.venv/bin/rehap

echo "Rehap — routine language and tools are installed in .venv"
echo
"$rehap" routine check routines/library/*.rehap
echo
cat <<'TEXT'
Where to look:
  routines/LANGUAGE.md                      the routine language, with examples
  .venv/bin/rehap routine check FILE        validate a routine (add --limits FILE for a patient)
  .venv/bin/rehap routine info FILE         duration, segments, peak speeds
  .venv/bin/rehap routine preview FILE --at SECONDS
  docs/ARCHITECTURE.md                      how the parts fit together
There is no console URL yet: the simulator, gateway and webapp are not built.
TEXT
