"""The competition's certificate authority and its certificates (the `cryptography` package).

One CA per competition signs the router's server certificate (its subject alternative name is
the host teams connect to, so that Zenoh's ``verify_name_on_connect`` holds) and one client
certificate per identity (common name = the team's name, or ``organiser``), which mutual TLS
matches against the access-control subjects (``cert_common_names``).
"""

from __future__ import annotations

import datetime
import ipaddress
from dataclasses import dataclass

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

VALID_DAYS = 365


@dataclass(frozen=True)
class KeyPair:
    """A certificate and its private key, both PEM."""

    certificate: bytes
    private_key: bytes


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    # PKCS#8: the form rustls (Zenoh's TLS) reads
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "fmrc competition"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _builder(subject: x509.Name, issuer: x509.Name, public_key, days: int) -> x509.CertificateBuilder:
    now = datetime.datetime.now(datetime.UTC)
    return (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer).public_key(public_key)
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))  # tolerate clocks a little behind
            .not_valid_after(now + datetime.timedelta(days=days)))


class CertificateAuthority:
    def __init__(self, name: str = "fmrc competition CA", days: int = VALID_DAYS) -> None:
        self._key = _key()
        self._name = _name(name)
        self._days = days
        self.certificate = (
            _builder(self._name, self._name, self._key.public_key(), days)
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False),
                           critical=True)
            .sign(self._key, hashes.SHA256()))

    @property
    def pem(self) -> KeyPair:
        return KeyPair(self.certificate.public_bytes(serialization.Encoding.PEM), _pem_key(self._key))

    def issue(self, common_name: str, *, server_host: str | None = None) -> KeyPair:
        """A leaf certificate: a client's (common name = identity) or, with ``server_host``, the
        router's, valid for that host name or IP address."""
        key = _key()
        usage = ExtendedKeyUsageOID.SERVER_AUTH if server_host else ExtendedKeyUsageOID.CLIENT_AUTH
        builder = (_builder(_name(common_name), self._name, key.public_key(), self._days)
                   .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                   .add_extension(x509.ExtendedKeyUsage([usage]), critical=False))
        if server_host is not None:
            try:
                alt: x509.GeneralName = x509.IPAddress(ipaddress.ip_address(server_host))
            except ValueError:
                alt = x509.DNSName(server_host)
            builder = builder.add_extension(x509.SubjectAlternativeName([alt]), critical=False)
        cert = builder.sign(self._key, hashes.SHA256())
        return KeyPair(cert.public_bytes(serialization.Encoding.PEM), _pem_key(key))


def common_name(certificate_pem: bytes) -> str:
    """The common name of a PEM certificate (what mutual TLS identifies a client by)."""
    cert = x509.load_pem_x509_certificate(certificate_pem)
    return cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
