"""gbtorch: online goal babbling (M. Rolf, PhD thesis, Bielefeld 2012) in PyTorch."""
__version__ = "0.1.0"


def inverse_model(path, trial="best", clamp: bool = False, verbose: bool = True):
    """One trial of a checkpoint as a plain nn.Module, goals (N, n) -> actions (N, m) (gbtorch.inverse)."""
    from .inverse import inverse_model as one_trial

    return one_trial(path, trial, clamp, verbose)
