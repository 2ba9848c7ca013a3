"""Placeholder: filled in by the block-library work (issue 3)."""
BLOCKS: list = []
