"""Estimators: disturbance observer (DOB) and reaction force observer (RFOB).

Each is a pure scalar kernel (``numba``-compiled, inlined into the sample loop,
callable from Python) plus the frequency-domain description used by the tests.
"""

from .dob import acceleration_to_current, dob_update
from .rfob import rfob_update

__all__ = ["acceleration_to_current", "dob_update", "rfob_update"]
