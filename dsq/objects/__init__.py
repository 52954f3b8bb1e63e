"""Procedural household-like objects built from primitives (stage ``synth``)."""
