"""The CAN contract shared by host and bench: one DBC file and its codec."""
