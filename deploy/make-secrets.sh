#!/usr/bin/env bash
# Makes the Zenoh credentials docker-compose.yml mounts as secrets, in
# deploy/secrets/ (git-ignored; mode 0700, files 0600):
#   zenoh-users.txt        the router's usrpwd dictionary: one "user:password" a line
#   IDENTITY.password      one identity's password (the service reads it at start)
# Identities: the arguments, default the ones docker-compose.yml and
# deploy/zenoh/router.json5 name. An identity that already has a password
# keeps it (run again after adding a device: only the new one is made).
#   deploy/make-secrets.sh                      # webapp gateway-rig-1 gateway-sim1 monitor
#   deploy/make-secrets.sh gateway-rig-2        # one more gateway
set -euo pipefail
dir="$(cd "$(dirname "$0")" && pwd)/secrets"
identities=("$@")
[ ${#identities[@]} -gt 0 ] || identities=(webapp gateway-rig-1 gateway-sim1 monitor)
umask 077
mkdir -p "$dir"
chmod 0700 "$dir"
users="$dir/zenoh-users.txt"
touch "$users"
for id in "${identities[@]}"; do
  [[ "$id" =~ ^[A-Za-z0-9][A-Za-z0-9._-]*$ ]] || { echo "make-secrets: bad identity name '$id'" >&2; exit 2; }
  if grep -q "^$id:" "$users"; then
    echo "make-secrets: $id already has a password (kept)"
    continue
  fi
  password="$(openssl rand -hex 24)"
  printf '%s' "$password" > "$dir/$id.password"
  printf '%s:%s\n' "$id" "$password" >> "$users"
  echo "make-secrets: made a password for $id"
done
echo "make-secrets: $users (restart the zenoh service to load new users)"
