import os
import sys
from pathlib import Path

# the ament index of the venv holds the .msg files the recorder embeds as schemas
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
# test modules share small helpers (pytest runs with --import-mode=importlib)
sys.path.insert(0, str(Path(__file__).resolve().parent))
