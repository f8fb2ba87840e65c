"""The host runtime: configuration, the exchange loop, the bench process, delays, recording."""
