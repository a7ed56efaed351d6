"""Prognosis: a valve's story and its type in, the model's answers out.

Thresholds and type tables, duty wear, the remaining life and its spread, the
posterior of a measured valve, fleet learning, the frequency response and the
simulation: every call into :mod:`engine` that makes an answer, with the
answers memoised in the service state. Registering a valve lives here as well,
since it checks the valve against its type's threshold.

May import :mod:`app.records` and the layers below it, and :mod:`engine`.
"""
