"""What a collage is shown and written as: POV-Ray scenes (:mod:`.pov`), shape thumbnails (:mod:`.thumbnail`), the
camera's framing (:mod:`.framing`) and patch colours (:mod:`.palette`)."""

from ..lazy import lazy_attributes

__getattr__ = lazy_attributes(__name__, ["framing", "palette", "pov", "thumbnail"])
