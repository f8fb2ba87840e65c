"""Command-line front ends: argument parsing, printing and exit codes; the domain code lives below."""
