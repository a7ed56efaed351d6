"""Planning: the due list, its work packages and the fleet ranking.

Built from the answers of :mod:`app.prognosis` for every valve on wing. May
import :mod:`app.prognosis`, :mod:`app.records` and the layers below them.
"""
