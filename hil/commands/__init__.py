"""Command-line front ends: argument parsing, printing and exit codes.

The domain code they call lives in the layers below (offline, host, substructures, link).
"""
