"""Model files: MADP's ``.dpomdp`` and SDM'Studio's ``.ndpomdp``.

One module per step of each format, so that reading, writing and building
can each be read (and changed) on their own:

* :mod:`~decpomdp.models.formats.dpomdp_reader`: ``.dpomdp`` text to a flat
  model (:func:`load_dpomdp`, :class:`DpomdpParseError`);
* :mod:`~decpomdp.models.formats.dpomdp_writer`: a model to ``.dpomdp`` text
  (:func:`save_dpomdp`);
* :mod:`~decpomdp.models.formats.dpomdp_names`: MADP's names and the comment
  that keeps labels that are not names, which the reader and the writer share;
* :mod:`~decpomdp.models.formats.ndpomdp_parser`: ``.ndpomdp`` text to its
  tables (:func:`read_ndpomdp`, :class:`NdpomdpFile`), with its errors and
  warnings;
* :mod:`~decpomdp.models.formats.ndpomdp_builder`: those tables to a factored
  model (:func:`load_ndpomdp`).

:func:`decpomdp.load` and :func:`decpomdp.save` choose among them by the
file's extension (:mod:`decpomdp.models.io`).
"""

from .dpomdp_reader import DpomdpParseError, load_dpomdp
from .dpomdp_writer import save_dpomdp
from .ndpomdp_builder import load_ndpomdp
from .ndpomdp_parser import NdpomdpFile, NdpomdpParseError, NdpomdpWarning, read_ndpomdp

__all__ = [
    "DpomdpParseError",
    "NdpomdpFile",
    "NdpomdpParseError",
    "NdpomdpWarning",
    "load_dpomdp",
    "load_ndpomdp",
    "read_ndpomdp",
    "save_dpomdp",
]
