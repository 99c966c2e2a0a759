"""A module whose own import fails: an installed extra with a broken dependency (see test_optional_extras)."""

import torch_mapirl_no_such_dependency  # noqa: F401
