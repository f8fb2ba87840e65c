"""The virtual physical substructure: the eCVT bench emulator, its own process and clock."""
