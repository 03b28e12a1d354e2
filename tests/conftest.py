"""Fixtures shared across the suite: the model (tests/model: inference; tests/lab/model: learning), a
self-signed TLS certificate and a token file (the access-control tests of both programs)."""

import numpy as np
import pytest

from protocol.model import load_default_model


@pytest.fixture(scope="session")
def model():
    return load_default_model()


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture(scope="session")
def tls_certificate(tmp_path_factory):
    """A self-signed certificate for localhost / 127.0.0.1 and its key, made here (PEM files):
    ``(cert_path, key_path)``.  Clients trust it by naming it as their CA (``--tls-ca``)."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "ninebyte test synthesizer")])
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=2))
            .add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost"),
                                                        x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                           critical=False)
            .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
            .sign(key, hashes.SHA256()))
    folder = tmp_path_factory.mktemp("tls")
    cert_path, key_path = folder / "cert.pem", folder / "key.pem"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    key_path.chmod(0o600)
    return cert_path, key_path


@pytest.fixture
def token_file(tmp_path):
    """A usable token file (mode 600) and its token: ``(path, token)``."""
    import secrets

    token = secrets.token_urlsafe(24)
    path = tmp_path / "ninebyte.token"
    path.write_text(token + "\n")
    path.chmod(0o600)
    return path, token
