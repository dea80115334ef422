"""In-process member handles: :class:`LocalHandle` runs a member's methods on its own thread and returns
``concurrent.futures.Future`` objects, as a Ray actor handle returns ObjectRefs, and :class:`LocalRuntime` waits on
and resolves them, so the :class:`~mapper_pbt.population.coordinator.Coordinator` drives members in this process
(``train --local``, the population benchmark, tests) exactly as it drives Ray actors."""

from __future__ import annotations

import concurrent.futures
from collections.abc import Iterable
from typing import Any

#: Member methods that run beside a running generation (Ray: the actor's "control" concurrency group);
#: ``call_control``: a member host's (population/host.py) way to them.
CONTROL_METHODS = frozenset({"request_stop", "call_control"})


def _resolve(value: Any) -> Any:
    return value.result() if isinstance(value, concurrent.futures.Future) else value


class _LocalMethod:
    def __init__(self, handle: LocalHandle, name: str, num_returns: int = 1) -> None:
        self._handle, self._name, self._num_returns = handle, name, num_returns

    def options(self, num_returns: int = 1) -> _LocalMethod:
        """As Ray's ``method.options(num_returns=n)``: ``remote`` then returns n futures, one per item of
        the method's returned sequence."""
        return _LocalMethod(self._handle, self._name, num_returns)

    def remote(self, *args: Any, **kwargs: Any) -> Any:
        handle = self._handle
        executor = handle._control if self._name in CONTROL_METHODS else handle._executor
        method = getattr(handle.target, self._name)

        def call() -> Any:
            return method(*[_resolve(a) for a in args], **{k: _resolve(v) for k, v in kwargs.items()})

        future = executor.submit(call)
        if self._num_returns == 1:
            return future
        parts = [concurrent.futures.Future() for _ in range(self._num_returns)]

        def split(done: concurrent.futures.Future) -> None:
            error = done.exception()
            for index, part in enumerate(parts):
                if error is not None:
                    part.set_exception(error)
                else:
                    part.set_result(done.result()[index])

        future.add_done_callback(split)
        return parts


class LocalHandle:
    """An in-process stand-in for a Ray actor handle: ``handle.method.remote(...)`` runs the method on the
    object's own thread (one call at a time, in submission order, as an actor) and returns a Future;
    Future arguments are resolved first, as Ray resolves ObjectRefs. :data:`CONTROL_METHODS` run on a
    second thread, so a stop request reaches a running generation."""

    def __init__(self, target: Any, name: str = "member") -> None:
        self.target = target
        self._executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix=name)
        self._control = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix=f"{name}-control")

    def __getattr__(self, name: str) -> _LocalMethod:
        if name.startswith("_") or not callable(getattr(self.target, name, None)):
            raise AttributeError(name)
        return _LocalMethod(self, name)

    def shutdown(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)
        self._control.shutdown(wait=False, cancel_futures=True)


class LocalRuntime:
    """Waits on and resolves the Futures of :class:`LocalHandle` calls (the in-process Ray)."""

    def wait(self, futures: Iterable[Any], timeout: float | None) -> set[Any]:
        done, _ = concurrent.futures.wait(list(futures), timeout=timeout)
        return set(done)

    def get(self, future: Any, timeout: float | None = None) -> Any:
        return future.result(timeout=timeout)

    def describe(self, error: BaseException) -> str:
        return f"{type(error).__name__}: {error}"

    def gone(self, error: BaseException, handle: Any) -> bool:
        """An in-process member never dies for good (``remote.RayRuntime.gone``): nothing to revive."""
        return False


# ---------------------------------------------------------------------- the coordinator
