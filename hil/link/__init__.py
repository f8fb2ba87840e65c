"""The link both nodes share.

The CAN contract, buses and transports, clock, faults, threads, errors.
"""
