"""crobo: visual state representations for robots (CroBo and its family)."""

__version__ = "0.1.0"


def load_encoder(spec, **kwargs):
    """Load a frozen encoder from a run folder, checkpoint or exported file. See crobo.encoders."""
    from crobo.encoders import load_encoder as _load

    return _load(spec, **kwargs)


__all__ = ["load_encoder", "__version__"]
