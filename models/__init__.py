"""Pure numerics of the case study: substructures, scenario, parameters, surrogates (no I/O, no clocks, no CAN)."""
