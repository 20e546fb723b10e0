"""railcosim: co-simulation of railway vehicle / track / soil dynamics."""
__version__ = "0.1.0"
