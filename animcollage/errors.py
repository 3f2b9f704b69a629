"""The one exception type for bad input.

Every stage raises :class:`InputError` for data it cannot use; the CLI turns it into one
``error: …`` line on stderr and exit code 2. The message says what is wrong and where
(file, frame, line), so it stands on its own. Input a stage can use, but not quite as asked,
gets an :class:`InputWarning` (``warnings.warn``), which the CLI prints as one ``warning: …`` line
and the Blender panel reports (both through :func:`input_warnings`).
"""

import contextlib
import warnings


class InputError(ValueError):
    """Bad input: a file, a frame, an argument. The message is shown to the user as is."""


class InputWarning(UserWarning):
    """Input a stage could use only in part as asked (the message says how); shown to the user as is."""


@contextlib.contextmanager
def input_warnings(tell):
    """Meanwhile every :class:`InputWarning`, each time it is raised (in any thread), goes to ``tell(message: str)``
    instead of stderr; other warnings are shown as usual. Warning filters and display are put back on leaving."""
    with warnings.catch_warnings():
        shown = warnings.showwarning
        warnings.simplefilter("always", InputWarning)
        warnings.showwarning = lambda message, category, *rest: (
            tell(str(message)) if issubclass(category, InputWarning) else shown(message, category, *rest))
        yield
