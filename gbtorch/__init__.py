"""gbtorch: online goal babbling (M. Rolf, PhD thesis, Bielefeld 2012) in PyTorch."""
__version__ = "0.1.0"
