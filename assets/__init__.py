"""Shipped data: trained checkpoints under `checkpoints/`."""
from pathlib import Path

ASSETS_DIR = Path(__file__).resolve().parent
CHECKPOINT_DIR = ASSETS_DIR / "checkpoints"
