"""The design-review report: one content model rendered to HTML and to PDF.

:mod:`.content` holds the document model (sections of paragraphs, equations,
tables and figures), :mod:`.build` computes it from the library,
:mod:`.html` and :mod:`.pdf` render it, :mod:`.write` writes the files atomically.
"""
