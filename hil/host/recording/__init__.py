"""Recorders: HDF5 time series, Rerun streams, CAN frame logs."""
