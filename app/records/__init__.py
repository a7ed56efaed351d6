"""Records: reading and writing the service's rows.

Valves, aircraft, installations, counter readings, oil samples, shop visits and
their voids, the valve types and their fleet populations, the audit trail, and
the stories read from them (:mod:`app.records.valve_history`). The service
state (:mod:`app.records.state`: the database and the memo caches) lives here
too, since every layer above reads through it.

May import :mod:`app.schemas`, :mod:`app.models`, :mod:`app.plots`,
:mod:`app.core` and :mod:`engine`; never the packages above it
(prognosis, planning, pages, api).
"""
