"""Experiments on the virtual rig: protocols, output files, figures."""
