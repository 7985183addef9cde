"""Identified muscle models and virtual-patient recovery, per patient."""
