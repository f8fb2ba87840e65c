"""Everything a host run writes: the output set, HDF5 and MF4 recordings, Rerun streams, CAN
frame logs, run metadata."""
