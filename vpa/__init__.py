"""vpa: record manipulation data, imagine plans with a Causal InfoGAN, act and replay them."""

__version__ = "0.1.0"
