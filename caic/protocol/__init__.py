"""The wire formats that both ends of a link speak, defined once: the host's drivers
(caic.drivers) and the emulated boards (firmware_sim) import this package, never each other.

- `caic.protocol.cia402`: the cable drive's CiA 402 / CiA 301 side: its EDS and DBC (devices/),
  the byte layouts of its PDO mappings, the controlword commands and statusword states (from
  canopen's profile), and the feed from a python-can reader into canopen's public entry.
- `caic.protocol.frame`: the serial board protocol (COBS, CRC-16, sequence numbers), run by the C
  codec of csrc/src/caic_frame.c in its own small extension (not the one holding the laws).

Importing it loads neither the controller nor the plant.
"""
