"""The package version: the one place it is written (``stretchskin.__version__``, the producer
string of archives, the glTF generator and ``stretchskin --version`` all read it here)."""
__version__ = "0.1.0"
