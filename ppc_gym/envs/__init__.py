"""Gymnasium environments: the PPC law is the inner loop, its gains are the action."""
