#!/bin/sh
# The image's entrypoint: takes the Zenoh password from a compose secret and
# runs the command as the unprivileged user `rehap`.
#
#   REHAP_ZENOH_PASSWORD_FILE   a file holding the password (/run/secrets/...):
#                               exported as $REHAP_ZENOH_PASSWORD, which
#                               `--zenoh-user` reads (never a flag: flags show in ps)
#   REHAP_SERIAL_DEVICE         the serial device passed through (gateways):
#                               its group is added, whatever its number on the host
set -eu
if [ -n "${REHAP_ZENOH_PASSWORD_FILE:-}" ]; then
  REHAP_ZENOH_PASSWORD="$(cat "$REHAP_ZENOH_PASSWORD_FILE")"
  export REHAP_ZENOH_PASSWORD
  unset REHAP_ZENOH_PASSWORD_FILE
fi
[ "$(id -u)" = 0 ] || exec "$@"
groups="$(id -g rehap)"
if [ -n "${REHAP_SERIAL_DEVICE:-}" ]; then
  if [ ! -e "$REHAP_SERIAL_DEVICE" ]; then
    echo "rehap-entrypoint: $REHAP_SERIAL_DEVICE is not there: is the device plugged in and passed through (devices:)?" >&2
    exit 1
  fi
  groups="$groups,$(stat -c %g "$REHAP_SERIAL_DEVICE")"
fi
export HOME=/var/lib/rehap
exec setpriv --reuid=rehap --regid=rehap --groups="$groups" -- "$@"
