"""ambdesign: from measurements of an AMB spindle to verified controller artefacts.

Folders follow the thesis (Rouhani 2021): ``bench`` is chapter 2 (the spindle and its
experiments), ``sim`` the closed-loop simulator every chapter is proved with, ``verify`` the
closed-loop scenarios; later stages add ``identify`` (ch. 2.1), ``stabilise`` (ch. 2.1, 6),
``detect`` (ch. 3, 4.3), ``invert`` (ch. 4.2, 5.5) and ``afc`` (ch. 5, 6).
"""

__version__ = "0.1.0"
