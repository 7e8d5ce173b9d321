"""The user study: design, questionnaires, tablet pages, simulated participants, report.

The top layer: it may import the runtime, the store and the behaviours' types.
"""
