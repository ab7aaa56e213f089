"""The ``owl`` backend: Pellet (OWL 2 + SWRL) over a task's generated ``task.owl``."""
