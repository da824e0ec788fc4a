"""The compiled loops (numba), below every layer that calls them.

One module per algorithm (:mod:`~dbnoil._kernels.episode`, :mod:`~dbnoil._kernels.gng`,
:mod:`~dbnoil._kernels.mjpf`, :mod:`~dbnoil._kernels.metrics`,
:mod:`~dbnoil._kernels.sequence`), each compiled with ``numba.njit(cache=True)`` at
import and imported lazily by the public function that runs it, which also offers the
readable numpy reference (``method="reference"``) that the tests compare it with. The
typed ``NamedTuple`` bundles that cross into them are in :mod:`~dbnoil._kernels.params`.
Nothing here imports the rest of dbnoil.
"""
