"""End-to-end fault injection for the grasp loop: ``python faults/run.py [--quick]``.

``recorder`` watches the wire, ``injectors`` corrupt it, ``harness`` runs the in-process loop,
``processes`` runs the nodes as real separate processes (kill tests), ``cases`` lists the faults and
their pass criteria, ``report`` writes ``docs/reliability.md``.
"""
