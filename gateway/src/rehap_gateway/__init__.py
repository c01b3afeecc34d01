"""The Rehap gateway: one process per device, next to it.

It owns the device's serial link, runs jobs, supervises, records every
run's telemetry and serves all of it on Zenoh (DESIGN §7). The layers, from
the bottom:

- ``rehap_gateway.protocol``: the device protocol of ``device/PROTOCOL.md``
  as pure code (frames, messages, the protocol hash, fault codes and the
  host's reliable sender). No I/O: the link layer feeds it bytes and writes
  what it returns.
"""

__version__ = "0.1.0"
