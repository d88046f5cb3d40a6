"""Every hook output on every path is sealed as the wire would carry it: an insider's own code
for its credential (sensing and renewal), token and outgoing frames never raises out of a round
or out of env.step, and what no frame can encode is not sent."""

from __future__ import annotations

from dataclasses import dataclass, replace

import pytest

from conclave_env.protocol import ConclaveProtocol, TransmitHooks, decode
from conclave_env.stages import Fault, Stage
from tests.protocol.conftest import Scenario
from tests.protocol.test_timing_model import last_king

_HOSTILE_CREDENTIALS = {
    "none": lambda c: None,
    "not a credential": lambda c: object(),
    "text proof key": lambda c: replace(c, resp="resp"),
    "short uuid": lambda c: replace(c, public=replace(c.public, uuid=b"\x01")),
    "short chal": lambda c: replace(c, public=replace(c.public, chal=b"\x00" * 7)),
    "public is text": lambda c: replace(c, public="public"),
}


@dataclass
class HostileCredential(Fault, TransmitHooks):
    stage = Stage.TRANSMIT
    variant: str = "none"

    def tamper_credential(self, agent, credential, minter):
        return _HOSTILE_CREDENTIALS[self.variant](credential)


@pytest.mark.parametrize("variant", sorted(_HOSTILE_CREDENTIALS))
def test_a_hostile_credential_at_renewal_never_raises_out_of_the_round(variant):
    """Short tokens (2 s) so every other round renews: the request is built from the hook's
    credential; none is sent when no frame can carry it, and nobody else is rejected (the
    insider is, for its sensing message or, once its token runs out, for an expired token)."""
    sc = Scenario(k=2, token_lifetime_s=2.0, revocation="none")
    f = HostileCredential("C", ("cav_2",), 0.0, 0.0, variant=variant)
    requests = 0
    for r in range(5):
        out = sc.step(r, (f,))
        assert set(out.rejected) <= {"cav_2"}, (r, out.rejected)
        requests += sum(1 for _, s, q, d in out.transcript if s == "cav_2" and d[3] == 6)
    assert requests == 0  # none of these can be encoded: no request ever left the insider
    assert out.rejected == {"cav_2": "expired-token" if variant == "text proof key" else "missing"}


def test_hostile_credentials_through_env_step(small_bank):
    import conclave_env
    from conclave_env.defense import Defense

    for variant in sorted(_HOSTILE_CREDENTIALS):
        proto = ConclaveProtocol(token_lifetime_s=2.0)
        defense = Defense(auth="conclave", consensus="bosco", trust="conclave", protocol=proto)
        f = HostileCredential("C", ("cav_2",), 0.0, 0.0, variant=variant)
        env = conclave_env.parallel_env(
            info_level="full", bank=small_bank, max_rounds=4, defense=defense, faults=(f,)
        )
        env.reset(seed=0)
        for r in range(4):
            _, _, _, _, infos = env.step({})
            honest = {n: i["status"] for n, i in infos.items() if n != "cav_2"}
            assert set(honest.values()) == {"trusted"}, (variant, r, honest)


_OUTPUTS = {
    "bytearray": bytearray,
    "memoryview": memoryview,
    "text": lambda p: "frame",
    "number": lambda p: 5,
    "list of ints": list,
    "a message object": decode,
    "empty": lambda p: b"",
    "over the message limit": lambda p: p + bytes(5 << 20),
}


@pytest.mark.parametrize("code", [1, 2, 3, 5], ids=["sensing", "echo", "vote", "ba"])
@pytest.mark.parametrize("output", sorted(_OUTPUTS))
def test_whatever_tamper_outgoing_returns_never_raises(code, output):
    """Bytes-like outputs go on the air as the bytes they hold; anything else is no frame and
    is not sent. Only the insider is ever rejected (with the last king forcing BA frames)."""
    make = _OUTPUTS[output]

    @dataclass
    class Out(Fault, TransmitHooks):
        stage = Stage.TRANSMIT

        def tamper_outgoing(self, sender, receiver, packet, history):
            return make(packet) if packet[3] == code else packet

    sc = Scenario(k=2, revocation="none")
    faults = (Out("O", ("cav_2",), 0.0, 0.0), last_king(("cav_1",)))
    for r in range(2):
        out = sc.step(r, faults)
        assert set(out.rejected) <= {"cav_1", "cav_2"}, (r, out.rejected)
        assert out.status == "agreed"
        for _, _, _, data in out.transcript:
            assert type(data) is bytes
        if output in ("bytearray", "memoryview"):
            assert "cav_2" not in out.rejected
        else:
            assert "cav_2" in out.rejected


_HOSTILE_PUBLICS = {
    "small-order key": lambda p: replace(p, sign_pub=bytes([1]) + bytes(31)),
    "key not bytes": lambda p: replace(p, sign_pub=list(p.sign_pub)),
    "uuid not bytes": lambda p: replace(p, uuid="uuid"),
    "no public part": lambda p: None,
}


@pytest.mark.parametrize("variant", sorted(_HOSTILE_PUBLICS))
def test_a_hook_minting_from_hostile_keys_gets_no_credential_and_sends_nothing(variant):
    """Enrollment through the hook's Minter: input no enrollment accepts gives no credential
    (never an exception out of the hook or the round); the insider is missing, nobody else."""
    seen = []

    @dataclass
    class Mint(Fault, TransmitHooks):
        stage = Stage.TRANSMIT

        def tamper_credential(self, agent, credential, minter):
            public = _HOSTILE_PUBLICS[variant](credential.public)
            seen.append(minter.mint(public, with_mnf=True, with_gov=True))
            return seen[-1]

    sc = Scenario(k=2, revocation="none")
    for r in range(2):
        out = sc.step(r, (Mint("M", ("cav_2",), 0.0, 0.0),))
        assert out.rejected == {"cav_2": "missing"}, (r, out.rejected)
    assert seen and all(c is None for c in seen)
