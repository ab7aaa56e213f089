"""The ASP backend: the task model of ``knowledge/model/peg_and_ring.lp`` solved by clingo."""
