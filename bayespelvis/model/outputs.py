"""Output laws: effects after ``H = T Z^-1 b`` that do not move the poles.

A measurement chain may delay every channel (anti-aliasing filters, a
sampling offset between force and response) or scale some channels (a wrong
sensitivity). An output law multiplies the structural receptances by a factor
per channel and line,

    H_out[i, omega] = F[i, omega] H[i, omega],   F = prod_laws F_law,

so it enters FRFs, Jacobians (``dH_out/dq = dF/dq H`` for its own parameters,
``F dH/dp`` for the others), the likelihood and simulated data, never the
poles or the fixed point.

======================  ===========================  ==================================
law                     factor ``F``                 parameters
======================  ===========================  ==================================
``time_delay``          ``exp(-j omega tau)``        ``tau`` (s), all channels
``channel_gain``        ``g`` on the named channels  ``g`` (1); not on every channel
======================  ===========================  ==================================

A gain common to all channels is exactly a scaling of ``M, K, C`` and cannot be
identified apart from them, so a gain on every output is refused.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import ModelError
from bayespelvis.model.spec import LawSpec, _get, _string
from bayespelvis.model.structure import Channel

__all__ = ["OUTPUT_LAWS", "ChannelGain", "OutputLaw", "TimeDelay", "build_output_laws"]

FloatOrArray = float | NDArray[np.float64]


class OutputLaw(ABC):
    """A factor per channel and line, ``F(omega; q)``, applied after ``T Z^-1 b``.

    Attributes
    ----------
    name : str
    parameters : tuple of str
    """

    name: str

    @property
    @abstractmethod
    def parameters(self) -> tuple[str, ...]:
        """Names of the law's parameters."""

    @abstractmethod
    def factor(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], n_out: int) -> NDArray[np.complex128]:
        """``F``, broadcastable to (n_out, n_freq), or (n_batch, n_out, n_freq) for (n_batch, 1) law values."""

    @abstractmethod
    def factor_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], n_out: int, name: str
    ) -> NDArray[np.complex128]:
        """``dF / d law[name]``, same shape as :meth:`factor`."""


@dataclass(frozen=True)
class TimeDelay(OutputLaw):
    """A delay ``tau`` on every channel, ``F = exp(-j omega tau)``."""

    parameter: str
    name: str = "time_delay"

    @property
    def parameters(self) -> tuple[str, ...]:
        return (self.parameter,)

    def factor(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], n_out: int) -> NDArray[np.complex128]:
        tau = law[self.parameter]
        return np.asarray(np.exp(-1j * omega * tau))[..., None, :]

    def factor_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], n_out: int, name: str
    ) -> NDArray[np.complex128]:
        if name != self.parameter:
            raise KeyError(name)
        return -1j * omega * self.factor(omega, law, n_out)


@dataclass(frozen=True)
class ChannelGain(OutputLaw):
    """A gain ``g`` on some channels (a sensitivity error), ``F_i = g`` for ``i`` in :attr:`rows`."""

    parameter: str
    rows: tuple[int, ...]
    name: str = "channel_gain"

    @property
    def parameters(self) -> tuple[str, ...]:
        return (self.parameter,)

    def _mask(self, n_out: int) -> NDArray[np.float64]:
        m = np.zeros((n_out, 1))
        m[list(self.rows)] = 1.0
        return m

    def factor(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], n_out: int) -> NDArray[np.complex128]:
        g = np.asarray(law[self.parameter], dtype=float)
        m = self._mask(n_out)
        return np.asarray((1.0 - m) + m * g[..., None], dtype=complex)

    def factor_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], n_out: int, name: str
    ) -> NDArray[np.complex128]:
        if name != self.parameter:
            raise KeyError(name)
        g = np.asarray(law[self.parameter], dtype=float)
        return np.asarray(self._mask(n_out) * np.ones_like(g)[..., None], dtype=complex)


class _OutputLawEntry:
    parameter_keys: ClassVar[tuple[str, ...]] = ("parameter",)
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {}
    other_keys: ClassVar[tuple[str, ...]] = ()


class _TimeDelayEntry(_OutputLawEntry):
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {"parameter": ("time",)}

    @staticmethod
    def build(spec: LawSpec, outputs: Sequence[Channel]) -> OutputLaw:
        return TimeDelay(spec.table["parameter"], name=str(spec.table.get("name", spec.law)))


class _ChannelGainEntry(_OutputLawEntry):
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {"parameter": ("factor",)}
    other_keys = ("channels",)

    @staticmethod
    def build(spec: LawSpec, outputs: Sequence[Channel]) -> OutputLaw:
        labels = [c.label for c in outputs]
        chans = _get(spec.table, "channels", spec.path)
        if not isinstance(chans, Sequence) or isinstance(chans, str) or not chans:
            raise ModelError(f"{spec.path}.channels: expected a non-empty list of output labels, got {chans!r}")
        rows = []
        for i, c in enumerate(chans):
            label = _string(c, f"{spec.path}.channels[{i}]")
            if label not in labels:
                raise ModelError(f"{spec.path}.channels[{i}]: no output is labelled {label!r} (outputs: {labels})")
            if labels.index(label) in rows:
                raise ModelError(f"{spec.path}.channels[{i}]: {label!r} is listed twice")
            rows.append(labels.index(label))
        if len(rows) == len(labels):
            raise ModelError(
                f"{spec.path}.channels: a gain on every output is a scaling of M, K and C and cannot be identified"
            )
        return ChannelGain(spec.table["parameter"], tuple(rows), name=str(spec.table.get("name", spec.law)))


#: ``law = NAME`` of an ``[[output_laws]]`` table -> its registry entry.
OUTPUT_LAWS: dict[str, type[_OutputLawEntry]] = {
    "time_delay": _TimeDelayEntry,
    "channel_gain": _ChannelGainEntry,
}


def build_output_laws(specs: Sequence[LawSpec], outputs: Sequence[Channel]) -> tuple[OutputLaw, ...]:
    """The output laws of a file's ``[[output_laws]]`` for the model's channels.

    Raises
    ------
    ModelError
        If a law's channels are bad, or the channel gains together cover every output (a common gain) or put
        two gains on one channel.
    """
    laws = tuple(OUTPUT_LAWS[s.law].build(s, outputs) for s in specs)  # type: ignore[attr-defined]
    gains = [(spec, law) for spec, law in zip(specs, laws, strict=True) if isinstance(law, ChannelGain)]
    seen: dict[int, str] = {}
    for spec, law in gains:
        for r in law.rows:
            if r in seen:
                raise ModelError(f"{spec.path}.channels: {outputs[r].label!r} already has the gain of {seen[r]}")
            seen[r] = spec.path
    if gains and len(seen) == len(outputs):
        raise ModelError(
            f"{gains[-1][0].path}.channels: the gains cover every output together: a scaling of M, K and C that "
            "cannot be identified; leave one channel without a gain"
        )
    return laws
