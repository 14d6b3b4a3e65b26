"""Every table the artifact writes, in one place: how a table is saved, and the builders of each kind.

:mod:`.save` writes a table (CSV + Markdown + provenance); the builders return ``DataFrame``\\ s:
:mod:`.study_tables` (the paper's Tables 5-8 and the other tables over runs), :mod:`.task_tables`
(a city's task dataset, notebook 03) and :mod:`.traffic_tables` (SUMO traffic, notebook 02).
"""

from .save import ODBL_ATTRIBUTION, save_table, to_markdown

__all__ = ["ODBL_ATTRIBUTION", "save_table", "to_markdown"]
