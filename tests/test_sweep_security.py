"""``rise-cbf sweep --scheduler``: TLS with Dask's security, plain TCP only to this machine.

The certificates are a throwaway CA and one node certificate made with openssl in the
test (nothing is downloaded); the scheduler is a LocalCluster started with TLS.
"""
from __future__ import annotations

import shutil
import subprocess

import pytest

from rise_cbf.harness.cli import main as cli_main
from rise_cbf.harness.sweep.run import run_sweep
from rise_cbf.harness.sweep.security import SchedulerSecurityError, is_loopback, scheduler_security, split_address
from rise_cbf.harness.sweep.spec import build_spec


@pytest.fixture(scope="module")
def certificates(tmp_path_factory):
    """{ca, cert, key}: a CA and a certificate for localhost signed by it (PEM files)."""
    openssl = shutil.which("openssl")
    if openssl is None:
        pytest.skip("openssl is not installed")
    d = tmp_path_factory.mktemp("tls")

    def run(*args):
        subprocess.run([openssl, *args], cwd=d, check=True, capture_output=True)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
        "-subj", "/CN=rise-cbf test CA")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "node.key", "-out", "node.csr", "-subj", "/CN=localhost")
    (d / "san.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run("x509", "-req", "-in", "node.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out",
        "node.pem", "-days", "2", "-extfile", "san.cnf")
    return {"ca": str(d / "ca.pem"), "cert": str(d / "node.pem"), "key": str(d / "node.key")}


def test_addresses_and_loopback():
    assert split_address("tls://10.0.0.5:8786") == ("tls", "10.0.0.5", "8786")
    assert split_address("head:8786") == ("tcp", "head", "8786")
    assert split_address("tcp://[::1]:8786") == ("tcp", "::1", "8786")
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("10.0.0.5") and not is_loopback("192.168.1.20")


@pytest.mark.parametrize("address, options, message", [
    ("tcp://10.0.0.5:8786", {}, "plain TCP to a non-loopback address: whoever reaches that scheduler can run code"),
    ("10.0.0.5:8786", {}, "plain TCP to a non-loopback address"),
    ("tls://10.0.0.5:8786", {}, "got no --tls-ca-file, --tls-cert, --tls-key"),
    ("tls://10.0.0.5:8786", {"ca_file": "/nonexistent/ca.pem", "cert": "/nonexistent/c.pem",
                             "key": "/nonexistent/k.pem"}, "--tls-ca-file: got '/nonexistent/ca.pem', expected an existing PEM file"),
    ("tcp://127.0.0.1:8786", {"ca_file": "ca.pem"}, "got TLS options for a plain tcp:// address"),
    ("ucx://10.0.0.5:8786", {}, "got the protocol 'ucx'"),
])
def test_unsafe_or_inconsistent_schedulers_are_refused(address, options, message):
    with pytest.raises(SchedulerSecurityError, match=message.replace("(", r"\(").replace(")", r"\)")):
        scheduler_security(address, **options)


def test_plain_tcp_to_this_machine_or_with_the_flag_is_accepted():
    assert scheduler_security("tcp://127.0.0.1:8786") is None
    assert scheduler_security("tcp://localhost:8786") is None
    assert scheduler_security("tcp://10.0.0.5:8786", allow_insecure_remote=True) is None


def test_cli_refuses_a_remote_tcp_scheduler_before_building(tmp_path, capsys):
    out = tmp_path / "s"
    rc = cli_main(["sweep", "--scenarios", "robot", "--vary", "beta=1,2", "--scheduler", "tcp://10.0.0.5:8786",
                   "--out", str(out)])
    assert rc == 2
    assert "plain TCP to a non-loopback address" in capsys.readouterr().err
    assert not (out / "fmus").exists()  # refused before anything was built or sent
    rc = cli_main(["sweep", "--scenarios", "robot", "--vary", "beta=1,2", "--tls-cert", "x.pem", "--out", str(out)])
    assert rc == 2 and "expected them only with a --scheduler address" in capsys.readouterr().err


def test_sweep_on_a_tls_scheduler(certificates, tmp_path):
    from distributed import LocalCluster, Security

    c = certificates
    server = Security(tls_ca_file=c["ca"], tls_scheduler_cert=c["cert"], tls_scheduler_key=c["key"],
                      tls_worker_cert=c["cert"], tls_worker_key=c["key"], tls_client_cert=c["cert"],
                      tls_client_key=c["key"], require_encryption=True)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, protocol="tls", security=server,
                      host="127.0.0.1", dashboard_address=":0") as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://")
        spec = build_spec(None, ["beta=1"], scenarios="robot", stop_time=0.2)
        # without the certificates the address is refused before any connection
        with pytest.raises(SchedulerSecurityError, match="expected --tls-ca-file, --tls-cert and --tls-key"):
            run_sweep(spec, tmp_path / "refused", scheduler=address, show_progress=False)
        security = scheduler_security(address, c["ca"], c["cert"], c["key"])
        result = run_sweep(spec, tmp_path / "sweep", scheduler=address, security=security, show_progress=False)
    (row,) = result["rows"]
    assert row["completed"], row.get("error")
    assert result["cluster"]["scheduler"].startswith("tls://") and result["cluster"]["kind"] == "remote"
