"""The host runtime: the exchange loop, delay statistics, recording and the hil-host CLI."""
