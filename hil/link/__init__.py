"""The link both nodes share.

``contract`` (DBC, codec, CRC, E2E), ``bus`` (bus specs, ``open_bus``), the project's python-can
interfaces (``multicast``, ``remote``), the loopback transport (``relay``, ``transport``),
``faults`` (the fault-injecting bus), ``session``, ``auth``, ``busload``, ``clock``, ``latency``,
``threads``, ``errors``.
"""
