"""The host: bus, clock, exchange loop, delay statistics, recording, study and reports."""
