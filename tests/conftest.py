import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

# the tests' soil runs cache their assembled soils in a folder of their own, not the user's
os.environ.setdefault("RAILCOSIM_CACHE_DIR", tempfile.mkdtemp(prefix="railcosim-test-cache-"))
