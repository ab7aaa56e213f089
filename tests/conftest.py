"""Suite-wide checks of the collection."""

from __future__ import annotations

from collections import Counter

import pytest


def pytest_configure(config: pytest.Config) -> None:
    if config.pluginmanager.hasplugin("xdist"):
        config.pluginmanager.register(_OneItemPerNodeId())


class _OneItemPerNodeId:
    """Under pytest-xdist, refuse a collection in which several items share a node id: file
    scheduling keys the items by node id and would run such items once, silently (the
    Makefile runs schemathesis's operations, which all share one, in a serial pytest)."""

    @pytest.hookimpl
    def pytest_xdist_node_collection_finished(self, node, ids: list[str]) -> None:
        shared = sorted(nodeid for nodeid, n in Counter(ids).items() if n > 1)
        if shared:
            pytest.exit(
                f"{len(shared)} node ids are each shared by several tests, which pytest-xdist "
                f"would run once: {shared[:3]}; run them in a pytest without -n",
                returncode=pytest.ExitCode.USAGE_ERROR,
            )
