"""The results layer: where a run's files live and what is in them.

``run_dir`` (``RunDir``: every path of a run), ``tables`` (every Parquet schema, the writer, compaction,
``read``), ``storage`` (a local path or an object-store URI), ``files`` (atomic writes) and ``lock`` (the
run's lease). Imports neither the world nor
torch nor ray.

``read`` is the public entry point::

    from mapper_pbt import results
    episodes = results.read("results/<run_id>", "episodes")
"""

from .run_dir import RunDir
from .tables import TABLES, ResultsError, read

__all__ = ["TABLES", "ResultsError", "RunDir", "read"]
