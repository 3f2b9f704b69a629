"""Built-in data: the demo creature (:mod:`.creature`), a walking animal with known parts, for the demo and tests."""

from ..lazy import lazy_attributes

__getattr__ = lazy_attributes(__name__, ["creature"])
