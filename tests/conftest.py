import pytest
from hypothesis import settings

from knee_ctl.config import scenario

# Tests check behaviour, not speed: these shared VMs stall for up to ~0.1 s, so hypothesis's
# per-example deadline would turn a stall into a failure. Speed is measured in bench/.
settings.register_profile("knee", deadline=None)
settings.load_profile("knee")


@pytest.fixture(scope="session")
def default_resolved():
    return scenario.load()
