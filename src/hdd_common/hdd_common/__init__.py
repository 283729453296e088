"""Shared protocol of the virtual HDD servo bench: what a controller plugin depends on."""
