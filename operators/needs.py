"""What an operator needs before it can run: until then its button is greyed out, and its tooltip says what to do.

An operator takes :class:`Needs` as a base and lists its needs, names of :data:`NEEDS`, in ``needs``; its
``poll`` checks them in order and gives Blender the message of the first one missing
(``poll_message_set``), which is also the error a script calling the operator gets.
"""

from . import collages, jobs, stages

NEEDS = {
    "idle": ("Wait for the running collage job to end (Esc cancels it)", lambda context: not jobs.busy()),
    "object_mode": ("Switch to Object Mode", lambda context: context.mode == 'OBJECT'),
    "source": ("Pick the animated mesh as Source", lambda context: context.scene.animcollage.source is not None),
    "segmentation": ("Run Segment first", lambda context: stages.segmented(context.scene.animcollage)),
    "match": ("Run Match first", lambda context: len(context.scene.animcollage.cells) > 0),
    "collage": ("Bake the collage first",
                lambda context: collages.collage_root(context.scene, context.scene.animcollage.source) is not None),
    "part": ("Select a part of the collage in the viewport", lambda context: bool(stages.picked_parts(context))),
}
"""Per need: the message when it is missing, and its test ``met(context) -> bool``."""


def unmet(context, needs):
    """The message of the first of ``needs`` (names of :data:`NEEDS`) that ``context`` lacks; None if it has them all."""
    return next((message for message, met in map(NEEDS.__getitem__, needs) if not met(context)), None)


class Needs:
    """Mixin for operators: ``poll`` is false, with the message of :func:`unmet`, until every one of ``needs`` is met."""

    needs = ()

    @classmethod
    def poll(cls, context):
        message = unmet(context, cls.needs)
        if message is not None:
            cls.poll_message_set(message)
        return message is None
