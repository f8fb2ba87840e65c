"""The link both nodes share: the CAN contract, buses and transports, clock, faults, threads, errors."""
