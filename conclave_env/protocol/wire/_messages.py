"""The protocol's messages as frozen dataclasses (their binary form: _bodies.py, _frames.py)."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

from conclave_env.report import SensingReport

CHAL_BYTES = 2048  # LtHash16_1024 state
SIG = 64
TAG = 16
KEY = 32
UUID = 16
NONCE = 16
AEAD_NONCE = 12

Value = bytes | None  # a report digest, or None: "nothing received from that sender"


_ATOMS = frozenset((bytes, str, int, float, bool, type(None)))


def immutable(value: object) -> bool:
    """Whether ``value`` is its own deep copy: an atom (bytes, str, a number, None) or a
    FrozenValue of such fields."""
    return type(value) in _ATOMS or (isinstance(value, FrozenValue) and value._immutable())


# --- authentication material --------------------------------------------------------------
class FrozenValue:
    """Mixin of a frozen dataclass of immutable fields: a deep copy is the object itself (as
    for a tuple of strings), which makes forks and copies of the protocol's state cheaper.
    Fields of any other type (a hostile participant's) are deep-copied as usual."""

    def _immutable(self) -> bool:
        for v in self.__dict__.values():  # a plain loop: forks call this for every token
            if type(v) not in _ATOMS and not (isinstance(v, FrozenValue) and v._immutable()):
                return False
        return True

    def __deepcopy__(self, memo: dict) -> Any:
        if self._immutable():
            return self
        fields = {k: copy.deepcopy(v, memo) for k, v in vars(self).items()}
        return type(self)(**fields)


@dataclass(frozen=True)
class PublicCredential(FrozenValue):
    """What a participant shows of its enrollment: UUID, public keys and Chal_c."""

    uuid: bytes
    sign_pub: bytes
    kx_pub: bytes
    chal: bytes  # Chal_c: LtHash of the two stakeholders' shares (2048 bytes)
    # each stakeholder's own Ed25519 signature over the identity (``credential_digest``):
    # peers verify both, so neither stakeholder nor the RSU alone can make a credential
    cert_mnf: bytes = bytes(64)
    cert_gov: bytes = bytes(64)


@dataclass(frozen=True)
class RoundToken(FrozenValue):
    """Chal_t: the RSU's statement, signed with the round key: binds name, keys and Chal_c."""

    name: str
    epoch: int
    uuid: bytes
    sign_pub: bytes
    kx_pub: bytes
    chal_digest: bytes  # SHA-256 of Chal_c as verified by the RSU
    issued_at: float
    signature: bytes


@dataclass(frozen=True)
class EpochKey(FrozenValue):
    """A round public key, attested by both stakeholders (part of Resp_t)."""

    epoch: int
    uuid_r: bytes
    round_pub: bytes
    att_mnf: bytes
    att_gov: bytes


# --- consensus round ----------------------------------------------------------------------
@dataclass(frozen=True)
class SensingMessage:
    """A participant's report for the round, with its credential and token; signed (broadcast)."""

    round: int
    sender: str
    credential: PublicCredential
    token: RoundToken
    report: SensingReport
    signature: bytes


@dataclass(frozen=True)
class EchoMessage:
    """The accumulated set (Bosco vote): per sender, the digest heard or None; MAC'd per link."""

    round: int
    sender: str
    receiver: str
    entries: tuple[tuple[str, Value], ...]
    tag: bytes


@dataclass(frozen=True)
class VoteMessage:
    """The Bosco outcome per sender (value, decided?); to every peer and to the RSU."""

    round: int
    sender: str
    receiver: str
    entries: tuple[tuple[str, Value, bool], ...]
    tag: bytes


@dataclass(frozen=True)
class BaStart:
    """The RSU's signed list of senders that need the underlying Byzantine agreement."""

    round: int
    epoch: int
    senders: tuple[str, ...]
    signature: bytes


@dataclass(frozen=True)
class BaMessage:
    """One step of the phase-king agreement (step 1 value, 2 proposal, 3 king); MAC'd."""

    round: int
    sender: str
    receiver: str
    phase: int
    step: int
    entries: tuple[tuple[str, Value], ...]  # proposals: None = no proposal
    tag: bytes


# --- renewal and distribution -------------------------------------------------------------
@dataclass(frozen=True)
class RenewalRequest:
    """A participant asks the RSU for round tokens; signed with its own key, nonce vs replay."""

    name: str
    credential: PublicCredential
    epoch: int
    nonce: bytes
    time: float
    proof: bytes  # HMAC(Resp_c, request digest): proves Resp_c without sending it
    signature: bytes


@dataclass(frozen=True)
class RenewalResponse:
    """The RSU's answer: a TokenBundle encrypted to the requester's X25519 key; round-key signed."""

    name: str
    epoch: int
    nonce: bytes
    granted: bool
    eph_pub: bytes
    aead_nonce: bytes
    ciphertext: bytes
    signature: bytes


@dataclass(frozen=True)
class TokenBundle:
    """Plaintext of a RenewalResponse: Chal_t (the token) and Resp_t (attested epoch keys)."""

    token: RoundToken
    epoch_keys: tuple[EpochKey, ...]
    rsu_kx_pub: bytes


@dataclass(frozen=True)
class RoundDistribution:
    """A stakeholder's part of an epoch's Sig_r, encrypted to the RSU; stakeholder-signed."""

    stakeholder: str
    epoch: int
    uuid_r: bytes
    eph_pub: bytes
    aead_nonce: bytes
    ciphertext: bytes
    signature: bytes


@dataclass(frozen=True)
class DistributionPayload:
    """Plaintext of a RoundDistribution."""

    share: bytes  # the stakeholder's LtHash share of Sig_r
    enroll_key: bytes  # lets the RSU recompute this stakeholder's enrollment shares
    round_pub: bytes
    attestation: bytes


Message = (
    SensingMessage
    | EchoMessage
    | VoteMessage
    | BaStart
    | BaMessage
    | RenewalRequest
    | RenewalResponse
    | TokenBundle
    | RoundDistribution
    | DistributionPayload
)
