import pytest

from facedit_models.data import default_data_root


@pytest.fixture(scope="session")
def data_root():
    root = default_data_root()
    if not (root / "rig" / "landmarks68.txt").exists():
        pytest.skip(f"shared data not found at {root}")
    return root


@pytest.fixture(scope="session")
def rig(data_root):
    from facedit_models.rig import Rig
    return Rig.load(data_root / "rig")
