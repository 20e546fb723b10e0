"""railcosim: co-simulation of railway vehicle / track / soil dynamics.

The Python API (:mod:`railcosim.api`): :func:`load_case`, :func:`simulate`, :func:`open_result`.
"""
__version__ = "0.1.0"
__all__ = ["load_case", "open_result", "simulate"]


def __getattr__(name: str):
    """The API functions, imported on first use (``import railcosim`` stays light)."""
    if name in __all__:
        from . import api
        return getattr(api, name)
    raise AttributeError(f"module 'railcosim' has no attribute {name!r}")
