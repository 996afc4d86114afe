"""Encoder (ViT), masking, decoder and the pre-training objective."""
