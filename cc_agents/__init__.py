"""causal-curiosity agents: experiment discovery, inference and transfer (later issues)."""

from cc_envs import __version__

__all__ = ["__version__"]
