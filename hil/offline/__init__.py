"""Offline work: coupled simulation, ROM builds, the parametric study, reports and the demo."""
