"""User files in and out: tables (CSV/JSON), the ``--out`` folder and its ``metadata.json``, scene and state files.

The io layer sits above ``core`` (it may build core objects from files, and core never reads a user's file) and
below ``cli``. Writing goes through :mod:`collapsecli._files` (atomic, umask-respecting, fsynced).

- :mod:`collapsecli.io.tables`: round-trip number text, CSV of named columns, JSON;
- :mod:`collapsecli.io.folders`: the ``--out`` policy and ``metadata.json``;
- :mod:`collapsecli.io.scenes`: three-body scene files and many-body state files (read and write).
"""

from collapsecli._files import FileWriteError, atomic_write_text
from collapsecli.io.folders import (OutputFolderError, check_output_dir, claim_output_dir, listed_files, metadata,
                                    prepare_output_dir, release_output_dir, remove_stale_files, write_metadata)
from collapsecli.io.tables import (csv_text, format_number, read_csv, read_json, rows_to_columns, to_json,
                                   write_csv, write_json, write_npz, write_table, _jsonable)

__all__ = ["FileWriteError", "OutputFolderError", "atomic_write_text", "check_output_dir", "csv_text",
           "format_number", "claim_output_dir", "listed_files", "metadata", "release_output_dir",
           "remove_stale_files", "prepare_output_dir", "read_csv", "read_json", "rows_to_columns",
           "to_json", "write_csv", "write_json", "write_metadata", "write_npz", "write_table"]
