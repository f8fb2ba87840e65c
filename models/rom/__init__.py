"""Reduced-order models of the brakes: experimental design, PCE, FFNN, compiled evaluators."""
