"""Synthetic RGB-D + force data: a fast procedural stand-in now, a physically based benchmark later."""
