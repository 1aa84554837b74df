"""`synth`: command line and orchestration (the only package that touches run directories)."""
__version__ = "0.1.0"
