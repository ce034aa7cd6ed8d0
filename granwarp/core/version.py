"""granwarp's version, in the ground floor so that every layer (file provenance, the CLI) can read it."""

__version__ = "0.1.0"
