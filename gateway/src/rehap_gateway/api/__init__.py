"""The gateway's Zenoh API: message models, key expressions, config, server and client.

``models`` (the JSON payloads) and ``keys`` (the key expressions) are the
contract; ``server`` serves a device service on Zenoh, ``client`` is the
small library the webapp and the monitor use, ``zenoh_config`` builds
loopback-only, scouting-off session configs. See ``gateway/README.md``.
"""
