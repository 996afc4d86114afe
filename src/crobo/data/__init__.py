"""Frame sources, view sampling and the embedded CLEVR-style data."""
