"""Reconstruction: from predicted DDF rays to object surfaces."""
