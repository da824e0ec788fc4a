"""The bottom layer: small pieces every other layer uses, none of them about the paper.

Argument checks (:mod:`~dbnoil._core.validation`), the one place where seeds become
generators (:mod:`~dbnoil._core.seeding`), atomic writes (:mod:`~dbnoil._core.atomic`),
bounded reading of files, zips and JSON (:mod:`~dbnoil._core.safe_reading`), the
versioned no-pickle container of saved models (:mod:`~dbnoil._core.persistence`), CSV
tables (:mod:`~dbnoil._core.tables`), short reprs (:mod:`~dbnoil._core.reprs`), lazy
package exports (:mod:`~dbnoil._core.lazy`) and the old flat module paths
(:mod:`~dbnoil._core.compat`). It imports nothing of dbnoil but :mod:`dbnoil.errors`
and :mod:`dbnoil._version`.
"""
