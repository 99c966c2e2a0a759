"""Compatibility module: [`Demonstrations`][] now lives in [`torch_mapirl.data`][].

``from torch_mapirl.demonstrations import Demonstrations`` keeps working; new code should import
from [`torch_mapirl.data`][] (or use ``torch_mapirl.Demonstrations``).
"""

from torch_mapirl.data.types import Demonstrations

__all__ = ["Demonstrations"]
