"""deploy/k8s against the binaries it runs and the image it runs them from.

Every overlay is rendered with ``kubectl kustomize`` (offline) in a copy of deploy/k8s whose
secrets ``make-secrets.sh`` makes at test time, parsed with PyYAML, and checked:

- every flag given to reach-server, reach-probe and lgp (commands, args, exec probes) is one
  the binary's ``--help`` lists (``lgp bench`` and ``lgp bench merge``: their own help), every
  ``$(VAR)`` names a variable of the container, every RLGP_* variable of the server is one of
  its settings;
- the server's config (the ConfigMap file ``--config`` names): its listen port is the
  Service's gRPC targetPort, the container's port and the probes' port, its metrics port the
  Service's metrics targetPort, and the Service exposes nothing else; its db lies on the
  claim's volume; its TLS and token files are files of a Secret mounted read-only where it
  says, the probes' CA too; the certificate is signed by that CA and names localhost (the
  probes) and the Service name the Jobs dial;
- the Indexed Job: ``--shard $(JOB_COMPLETION_INDEX)/N`` with N its completions, one output
  folder per shard on a ReadWriteMany claim, ``--server`` the Service's DNS name and port over
  https, the server's scenario, the CA and a query token of the server's token file; the
  merge Job reads exactly the N shard folders on the same claim and is created suspended;
- every container has requests and limits (the server's at least the measured memory), runs
  as the image's non-root user with a read-only root file system;
- the NetworkPolicy selects the server's pods and opens exactly the Service's ports: gRPC to
  the bench pods' label, metrics to a namespace selector;
- the image, binary paths and scenario folder are those of deploy/container;
- the config passes ``reach-server --config FILE --print-config`` on this machine (its paths
  mapped from the image's to the repository's and the test's secrets).

Each check is shown to reject a broken copy of the rendered objects (``BROKEN`` below).
"""

from __future__ import annotations

import base64
import copy
import os
import re
import shutil
import signal
import socket
import subprocess
import time
import tomllib
import urllib.request
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path, PurePosixPath
from urllib.parse import urlsplit

import pytest
import yaml

from conftest import REPO, Program, clean_env, find_tool

K8S = REPO / "deploy" / "k8s"
CONTAINER = REPO / "deploy" / "container"
OVERLAYS = sorted(
    d.name for d in (K8S / "overlays").iterdir() if (d / "kustomization.yaml").is_file()
)
# The workspaces the issue asks for at least.
REQUIRED_OVERLAYS = {"pick_place", "sorting"}
PROGRAMS = ("reach-server", "reach-probe", "lgp")
# The highest RSS of the server measured under load with the default caps: 114 MiB in
# BENCHMARKS.md ("The node cap under the mixed load", 32 clients, 60 s), 136 MiB in the 180 s
# run deploy/k8s/README.md reports ("Resources"). The server's memory request must hold it.
MEASURED_SERVER_RSS_MIB = 136
INDEX = "$(JOB_COMPLETION_INDEX)"
INDEX_ANNOTATION = "metadata.annotations['batch.kubernetes.io/job-completion-index']"
CLUSTER_DOMAIN = "cluster.local"
VAR_REF = re.compile(r"\$\(([A-Za-z_][A-Za-z0-9_]*)\)")


# --- rendering --------------------------------------------------------------------------------


@dataclass
class Rendered:
    name: str
    objects: list[dict]
    tree: Path  # the copy of deploy/k8s it was rendered from (secrets included)


@pytest.fixture(scope="session")
def k8s_copy(tmp_path_factory, openssl) -> Path:
    """deploy/k8s copied without any secrets it holds, then make-secrets.sh run in the copy."""
    tree = tmp_path_factory.mktemp("k8s") / "k8s"
    shutil.copytree(K8S, tree, ignore=shutil.ignore_patterns("secrets", "ca"))
    env = clean_env()
    env["PATH"] = f"{openssl.parent}{os.pathsep}{env.get('PATH', '')}"
    out = subprocess.run(
        ["bash", str(tree / "make-secrets.sh")],
        capture_output=True, text=True, timeout=120, env=env, check=False,
    )
    assert out.returncode == 0, f"make-secrets.sh failed: {out.stderr}"
    for name in OVERLAYS:
        for f in ("tls.crt", "tls.key", "tokens", "query-token", "ca.pem"):
            assert (tree / "overlays" / name / "secrets" / f).is_file(), f"{name}: no {f}"
    return tree


@pytest.fixture(scope="session")
def rendered(k8s_copy, kubectl) -> dict[str, Rendered]:
    out = {}
    for name in OVERLAYS:
        r = subprocess.run(
            [str(kubectl), "kustomize", str(k8s_copy / "overlays" / name)],
            capture_output=True, text=True, timeout=120, check=False,
        )
        assert r.returncode == 0, f"kubectl kustomize overlays/{name}: {r.stderr}"
        objects = [o for o in yaml.safe_load_all(r.stdout) if o]
        out[name] = Rendered(name, objects, k8s_copy)
    return out


@pytest.fixture(scope="session")
def programs(program) -> dict[str, Program]:
    return {name: program(name) for name in PROGRAMS}


# --- the image (deploy/container) -------------------------------------------------------------


@dataclass(frozen=True)
class Image:
    ref: str  # the image the build script tags
    bin_dir: str  # where the binaries are
    scenarios: str  # where scenarios/ is copied
    user: int  # USER


def read_image() -> tuple[Image | None, list[str]]:
    """What deploy/container says of the image; the problems when it says too little."""
    problems = []
    cf = CONTAINER / "Containerfile"
    script = CONTAINER / "build-and-smoke.sh"
    if not cf.is_file() or not script.is_file():
        return None, [f"{cf} or {script} is missing: the image cannot be checked"]
    text = cf.read_text()
    entry = re.search(r'^ENTRYPOINT \["([^"]+)"', text, re.M)
    scen = re.search(r"cp -r /src/scenarios (\S+?);?\s", text)
    user = re.search(r"^USER (\d+)", text, re.M)
    ref = re.search(r"RLGP_IMAGE:-([^}]+)\}", script.read_text())
    for what, m in (("ENTRYPOINT", entry), ("the scenarios' copy", scen), ("USER", user),
                    ("the image's name (RLGP_IMAGE)", ref)):
        if m is None:
            problems.append(f"deploy/container: cannot find {what}")
    if problems:
        return None, problems
    return Image(
        ref=ref.group(1),
        bin_dir=str(PurePosixPath(entry.group(1)).parent),
        scenarios="/" + scen.group(1).strip("/"),
        user=int(user.group(1)),
    ), []


# --- reading the objects ----------------------------------------------------------------------


def labels(obj: dict) -> dict:
    return (obj.get("metadata") or {}).get("labels") or {}


def name_of(obj: dict) -> str:
    return (obj.get("metadata") or {}).get("name", "?")


def of_kind(objs: list[dict], kind: str) -> list[dict]:
    return [o for o in objs if o.get("kind") == kind]


def find(objs: list[dict], kind: str, name: str) -> dict | None:
    return next((o for o in of_kind(objs, kind) if name_of(o) == name), None)


def pod_spec(workload: dict) -> dict:
    return ((workload.get("spec") or {}).get("template") or {}).get("spec") or {}


def pod_labels(workload: dict) -> dict:
    return labels((workload.get("spec") or {}).get("template") or {})


def workloads(objs: list[dict]) -> list[dict]:
    return [o for o in objs if o.get("kind") in ("StatefulSet", "Deployment", "Job", "Pod")]


def containers(spec: dict) -> list[dict]:
    return list(spec.get("initContainers") or []) + list(spec.get("containers") or [])


def program_of(container: dict) -> str | None:
    cmd = container.get("command") or []
    return PurePosixPath(cmd[0]).name if cmd else None


def selects(selector: dict | None, pod: dict) -> bool:
    """matchLabels (or a plain Service selector) all found in ``pod``; empty selects nothing."""
    if not selector:
        return False
    match = selector.get("matchLabels", selector) if "matchLabels" in selector else selector
    if selector.get("matchExpressions"):
        return False
    return bool(match) and all(pod.get(k) == v for k, v in match.items())


def decoded(secret: dict) -> dict[str, str]:
    out = {k: base64.b64decode(v).decode() for k, v in (secret.get("data") or {}).items()}
    out.update(secret.get("stringData") or {})
    return out


def volume_files(objs: list[dict], volume: dict) -> tuple[str, dict[str, str]] | None:
    """(kind, {file name: content}) of a ConfigMap or Secret volume; None for other kinds."""
    if "configMap" in volume:
        src, kind = volume["configMap"], "ConfigMap"
        obj = find(objs, kind, src.get("name", ""))
        data = dict((obj or {}).get("data") or {})
    elif "secret" in volume:
        src, kind = volume["secret"], "Secret"
        obj = find(objs, kind, src.get("secretName", ""))
        data = decoded(obj) if obj else {}
    else:
        return None
    if src.get("items"):
        data = {i["path"]: data[i["key"]] for i in src["items"] if i.get("key") in data}
    return kind, data


def mounted_file(objs: list[dict], spec: dict, container: dict, path: str):
    """What provides the file ``path`` in ``container``: (kind, content, mount) or a reason."""
    vols = {v.get("name"): v for v in spec.get("volumes") or []}
    p = PurePosixPath(path)
    for m in container.get("volumeMounts") or []:
        if str(p.parent) != m.get("mountPath", "").rstrip("/") or m.get("subPath"):
            continue
        vol = vols.get(m.get("name"))
        files = volume_files(objs, vol) if vol else None
        if files is None:
            return f"{path}: the volume mounted at {p.parent} is no ConfigMap or Secret"
        kind, data = files
        if p.name not in data:
            return f"{path}: the {kind} mounted at {p.parent} has no key {p.name}"
        return kind, data[p.name], m
    return f"{path}: nothing is mounted at {p.parent}"


def quantity(q) -> float:
    """A Kubernetes quantity as a number (bytes or cores)."""
    s = str(q)
    units = {"Ki": 2**10, "Mi": 2**20, "Gi": 2**30, "Ti": 2**40, "k": 1e3, "M": 1e6,
             "G": 1e9, "m": 1e-3}
    for u, f in units.items():
        if s.endswith(u):
            return float(s[: -len(u)]) * f
    return float(s)


def ports_text(ports) -> str:
    """Ports in order, numbers first (a name that resolved to nothing shows as None)."""
    return str(sorted(ports, key=lambda p: (not isinstance(p, int), p if isinstance(p, int) else 0, str(p))))


def port_of(address: str) -> int | None:
    try:
        return int(address.rsplit(":", 1)[1])
    except (IndexError, ValueError):
        return None


def value_after(words: list[str], flag: str) -> str | None:
    for i, w in enumerate(words):
        if w == flag and i + 1 < len(words):
            return words[i + 1]
        if w.startswith(flag + "="):
            return w.split("=", 1)[1]
    return None


def env_value(objs: list[dict], container: dict, name: str):
    """The value of the container's variable ``name`` (INDEX for the completion index), or a
    problem (str prefixed with '!')."""
    for e in container.get("env") or []:
        if e.get("name") != name:
            continue
        if "value" in e:
            return e["value"]
        ref = e.get("valueFrom") or {}
        if "fieldRef" in ref:
            if ref["fieldRef"].get("fieldPath") == INDEX_ANNOTATION:
                return INDEX
            return "!" + f"{name} comes from {ref['fieldRef'].get('fieldPath')}"
        for key, kind in (("configMapKeyRef", "ConfigMap"), ("secretKeyRef", "Secret")):
            if key in ref:
                obj = find(objs, kind, ref[key].get("name", ""))
                if obj is None:
                    return "!" + f"{name}: no {kind} {ref[key].get('name')}"
                data = decoded(obj) if kind == "Secret" else (obj.get("data") or {})
                if ref[key].get("key") not in data:
                    return "!" + f"{name}: {kind} {name_of(obj)} has no key {ref[key].get('key')}"
                return data[ref[key]["key"]]
        return "!" + f"{name}: a kind of valueFrom this test does not read"
    return "!" + f"{name} is not a variable of the container"


def expanded(objs: list[dict], container: dict, words: list[str]) -> tuple[list[str], list[str]]:
    """``words`` with their $(VAR) replaced as the kubelet does (the index kept as INDEX)."""
    problems, out = [], []
    for w in words:
        def sub(m):
            v = env_value(objs, container, m.group(1))
            if isinstance(v, str) and v.startswith("!"):
                problems.append(v[1:])
                return m.group(0)
            return v

        out.append(VAR_REF.sub(sub, w))
    return out, problems


@lru_cache(maxsize=None)
def cert_facts(openssl: str, cert_pem: str, ca_pem: str) -> tuple[bool, frozenset[str]]:
    """(signed by ca_pem, the DNS and IP names of cert_pem)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        cert, ca = Path(d, "cert.pem"), Path(d, "ca.pem")
        cert.write_text(cert_pem)
        ca.write_text(ca_pem)
        verify = subprocess.run([openssl, "verify", "-CAfile", str(ca), str(cert)],
                                capture_output=True, text=True, check=False)
        ext = subprocess.run([openssl, "x509", "-in", str(cert), "-noout", "-ext",
                              "subjectAltName"], capture_output=True, text=True, check=False)
    names = frozenset(re.findall(r"(?:DNS|IP Address):([^,\s]+)", ext.stdout))
    return verify.returncode == 0, names


# --- the checks -------------------------------------------------------------------------------


@dataclass
class Ctx:
    programs: dict[str, Program]
    openssl: str
    image: Image | None


def flag_problems(ctx: Ctx, where: str, prog: str, words: list[str]) -> list[str]:
    p = ctx.programs[prog]
    path = p.command_path(words) if prog == "lgp" else ()
    known = p.flags(*path)
    shown = " ".join((prog, *path))
    return [
        f"{where}: passes {w.split('=')[0]}, which `{shown}` does not take"
        for w in words
        if w.startswith("-") and w != "-" and w.split("=")[0] not in known
    ]


def check_commands(objs: list[dict], ctx: Ctx) -> list[str]:
    """Flags against --help, $(VAR)s defined, probes that run reach-probe, RLGP_* settings."""
    out = []
    for w in workloads(objs):
        spec = pod_spec(w)
        for c in containers(spec):
            where = f"{w['kind']}/{name_of(w)} container {c.get('name')}"
            prog = program_of(c)
            if prog not in PROGRAMS:
                out.append(f"{where}: runs {c.get('command')}, none of {', '.join(PROGRAMS)} "
                           "(give the command explicitly)")
                continue
            words = list(c.get("command", [])[1:]) + list(c.get("args") or [])
            out += flag_problems(ctx, where, prog, words)
            defined = {e.get("name") for e in c.get("env") or []}
            for var in VAR_REF.findall(" ".join(words)):
                if var not in defined:
                    out.append(f"{where}: $({var}) is not a variable of the container "
                               "(Kubernetes would pass it as written)")
            if prog == "reach-server":
                allowed = ctx.programs[prog].env_names()
                for e in c.get("env") or []:
                    n = e.get("name", "")
                    if n.startswith("RLGP_") and n not in allowed:
                        out.append(f"{where}: sets {n}, which is no setting of reach-server")
                if pod_spec(w).get("enableServiceLinks") is not False:
                    out.append(f"{where}: enableServiceLinks is not false (Service variables "
                               "would join the server's environment)")
                for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
                    pr = c.get(probe)
                    if not pr:
                        out.append(f"{where}: no {probe}")
                        continue
                    cmd = (pr.get("exec") or {}).get("command") or []
                    if not cmd or PurePosixPath(cmd[0]).name != "reach-probe":
                        out.append(f"{where}: {probe} is not an exec of reach-probe (the "
                                   "kubelet's grpc probe cannot do TLS)")
                        continue
                    out += flag_problems(ctx, f"{where} {probe}", "reach-probe", cmd[1:])
                    if VAR_REF.search(" ".join(cmd)):
                        out.append(f"{where}: {probe} uses $(VAR), which probes do not expand")
    return out


@dataclass
class Server:
    workload: dict
    container: dict
    config: dict
    problems: list[str]


def server_of(objs: list[dict]) -> Server | None:
    sets = [w for w in of_kind(objs, "StatefulSet")
            if any(program_of(c) == "reach-server" for c in containers(pod_spec(w)))]
    if len(sets) != 1:
        return None
    sts = sets[0]
    spec = pod_spec(sts)
    c = next(c for c in containers(spec) if program_of(c) == "reach-server")
    words = list(c.get("command", [])[1:]) + list(c.get("args") or [])
    path = value_after(words, "--config")
    if path is None:
        return Server(sts, c, {}, ["the server is given no --config"])
    got = mounted_file(objs, spec, c, path)
    if isinstance(got, str):
        return Server(sts, c, {}, [f"--config {got}"])
    kind, text, mount = got
    problems = []
    if kind != "ConfigMap":
        problems.append(f"--config {path} comes from a {kind}, not a ConfigMap")
    if not mount.get("readOnly"):
        problems.append(f"the config's mount {mount.get('mountPath')} is not read-only")
    try:
        config = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        return Server(sts, c, {}, problems + [f"--config {path} is not TOML: {e}"])
    for key in ("scenario", "db", "listen", "tls_cert", "tls_key", "token_file",
                "metrics_listen"):
        if key not in config:
            problems.append(f"the config sets no {key}")
    return Server(sts, c, config, problems)


def container_ports(container: dict) -> dict[str, int]:
    return {p["name"]: p["containerPort"] for p in container.get("ports") or [] if "name" in p}


def target_number(target, container: dict):
    return container_ports(container).get(target) if isinstance(target, str) else target


def service_of(objs: list[dict], srv: Server) -> dict | None:
    pods = pod_labels(srv.workload)
    svcs = [s for s in of_kind(objs, "Service") if selects((s.get("spec") or {}).get("selector"), pods)]
    return svcs[0] if len(svcs) == 1 else None


def check_server(objs: list[dict], ctx: Ctx) -> list[str]:
    """The config against the Service, ports, probes, claim, mounts and certificate."""
    srv = server_of(objs)
    if srv is None:
        return ["not exactly one StatefulSet runs reach-server"]
    out = list(srv.problems)
    sts, c, cfg = srv.workload, srv.container, srv.config
    spec = pod_spec(sts)
    if (sts.get("spec") or {}).get("replicas") != 1:
        out.append("the server's StatefulSet does not run one replica (one server per workspace)")
    listen, metrics = cfg.get("listen", ""), cfg.get("metrics_listen", "")
    lp, mp = port_of(listen), port_of(metrics)
    host = listen.rsplit(":", 1)[0].strip("[]")
    if host not in ("0.0.0.0", "::"):
        out.append(f"listen {listen}: not every address of the pod, the Service cannot reach it")
    if container_ports(c).get("grpc") != lp:
        out.append(f"containerPort grpc {container_ports(c).get('grpc')} is not the listen port {lp}")
    if container_ports(c).get("metrics") != mp:
        out.append(f"containerPort metrics {container_ports(c).get('metrics')} is not the "
                   f"metrics_listen port {mp}")
    svc = service_of(objs, srv)
    if svc is None:
        out.append("not exactly one Service selects the server's pods")
    else:
        ports = {p.get("name"): p for p in (svc.get("spec") or {}).get("ports") or []}
        for pname, want in (("grpc", lp), ("metrics", mp)):
            got = target_number(ports.get(pname, {}).get("targetPort"), c)
            if got != want:
                out.append(f"the Service's {pname} targetPort is {got}, the config's port {want}")
        extra = {target_number(p.get("targetPort"), c) for p in ports.values()} - {lp, mp}
        if extra:
            out.append(f"the Service exposes {ports_text(extra)}, on which the server does not listen")
        if (sts.get("spec") or {}).get("serviceName") != name_of(svc):
            out.append(f"the StatefulSet's serviceName is not the Service {name_of(svc)}")
    # The probes: this pod's own address, the listen port, the CA of a mounted Secret.
    ca_pem = None
    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
        cmd = ((c.get(probe) or {}).get("exec") or {}).get("command") or []
        addr = value_after(cmd, "--addr")
        if addr is None:
            out.append(f"{probe}: no --addr (the default is 127.0.0.1:50051)")
            continue
        u = urlsplit(addr if "://" in addr else f"http://{addr}")
        if u.port != lp:
            out.append(f"{probe}: --addr {addr} is not the listen port {lp}")
        if u.hostname not in ("localhost", "127.0.0.1", "::1"):
            out.append(f"{probe}: --addr {addr} is not the pod's own address")
        if "tls_cert" in cfg and u.scheme != "https":
            out.append(f"{probe}: --addr {addr} is not https://, but the server serves TLS")
        ca = value_after(cmd, "--tls-ca")
        if "tls_cert" in cfg:
            got = mounted_file(objs, spec, c, ca) if ca else "no --tls-ca"
            if isinstance(got, str):
                out.append(f"{probe}: {got}")
            else:
                ca_pem = got[1]
    # The library on the claim's volume.
    claims = {t["metadata"]["name"] for t in (sts.get("spec") or {}).get("volumeClaimTemplates") or []}
    db = PurePosixPath(cfg.get("db", "?"))
    on_claim = [m for m in c.get("volumeMounts") or []
                if m.get("name") in claims and PurePosixPath(m["mountPath"]) in db.parents]
    if not claims:
        out.append("the StatefulSet has no volumeClaimTemplates (the library would be lost)")
    elif not on_claim:
        out.append(f"db {db} is not on the claim's volume "
                   f"({[m.get('mountPath') for m in c.get('volumeMounts') or [] if m.get('name') in claims]})")
    # TLS and tokens: files of a Secret mounted read-only where the config says.
    files = {}
    for key in ("tls_cert", "tls_key", "token_file"):
        if key not in cfg:
            continue
        got = mounted_file(objs, spec, c, cfg[key])
        if isinstance(got, str):
            out.append(f"{key} {got}")
            continue
        kind, text, mount = got
        if kind != "Secret":
            out.append(f"{key} {cfg[key]} comes from a {kind}, not a Secret")
        if not mount.get("readOnly"):
            out.append(f"{key}: the mount {mount.get('mountPath')} is not read-only")
        files[key] = text
    if "tls_cert" in files and ca_pem is not None:
        signed, names = cert_facts(ctx.openssl, files["tls_cert"], ca_pem)
        if not signed:
            out.append("the server's certificate is not signed by the probes' CA")
        if "localhost" not in names:
            out.append(f"the server's certificate does not name localhost (the probes): {sorted(names)}")
        if svc is not None:
            svc_name = name_of(svc)
            if svc_name not in names:
                out.append(f"the server's certificate does not name its Service {svc_name}")
    return out


def token_roles(text: str) -> dict[str, str]:
    """token -> role of a token file."""
    out = {}
    for line in text.splitlines():
        parts = line.split("#", 1)[0].split()
        if len(parts) == 2:
            out[parts[1]] = parts[0]
    return out


def lgp_jobs(objs: list[dict], ctx: Ctx, sub: tuple[str, ...]) -> list[tuple[dict, dict, list[str]]]:
    """(job, container, expanded words) of the Jobs that run ``lgp SUB...``."""
    out = []
    for job in of_kind(objs, "Job"):
        for c in containers(pod_spec(job)):
            if program_of(c) != "lgp":
                continue
            words = list(c.get("command", [])[1:]) + list(c.get("args") or [])
            if ctx.programs["lgp"].command_path(words) == sub:
                out.append((job, c, words))
    return out


def claim_path(objs: list[dict], job: dict, container: dict, path: str):
    """(claimName, path inside the claim) of ``path``, or a reason."""
    vols = {v.get("name"): v for v in pod_spec(job).get("volumes") or []}
    p = PurePosixPath(path)
    for m in container.get("volumeMounts") or []:
        mp = PurePosixPath(m.get("mountPath", "/nonexistent"))
        pvc = (vols.get(m.get("name")) or {}).get("persistentVolumeClaim")
        if pvc and (p == mp or mp in p.parents):
            claim = find(objs, "PersistentVolumeClaim", pvc.get("claimName", ""))
            if claim is None:
                return f"{path}: no PersistentVolumeClaim {pvc.get('claimName')}"
            if "ReadWriteMany" not in (claim.get("spec") or {}).get("accessModes", []):
                return f"{path}: the claim {name_of(claim)} is not ReadWriteMany (shards on several nodes)"
            return pvc["claimName"], str(p.relative_to(mp))
    return f"{path}: on no PersistentVolumeClaim"


def check_jobs(objs: list[dict], ctx: Ctx) -> list[str]:
    """The Indexed bench Job against the Service, the server's config and the merge Job."""
    out = []
    srv = server_of(objs)
    svc = service_of(objs, srv) if srv else None
    benches = lgp_jobs(objs, ctx, ("bench",))
    merges = lgp_jobs(objs, ctx, ("bench", "merge"))
    if len(benches) != 1 or len(merges) != 1:
        return [f"{len(benches)} bench Jobs and {len(merges)} merge Jobs, not one of each"]
    job, c, words = benches[0]
    words, problems = expanded(objs, c, words)
    out += [f"bench Job: {p}" for p in problems]
    js = job.get("spec") or {}
    n = js.get("completions")
    if js.get("completionMode") != "Indexed":
        out.append("the bench Job is not Indexed (JOB_COMPLETION_INDEX would not be set)")
    if js.get("suspend") is not True:
        out.append("the bench Job is not created suspended (it would start before the server is ready)")
    shard = value_after(words, "--shard") or ""
    if shard != f"{INDEX}/{n}":
        out.append(f"--shard {shard!r} is not {INDEX}/{n} (the Job's completions)")
    shard_out = value_after(words, "--out") or ""
    if INDEX not in shard_out:
        out.append(f"--out {shard_out!r} is not one folder per shard (no {INDEX} in it)")
    shard_dirs = set()
    for k in range(n or 0):
        got = claim_path(objs, job, c, shard_out.replace(INDEX, str(k)))
        if isinstance(got, str):
            out.append(f"bench Job --out {got}")
            break
        shard_dirs.add(got)
    # The server it asks: the Service's name and port, https when the server serves TLS.
    server = value_after(words, "--server")
    if srv is None or svc is None:
        out.append("no server and Service to check --server against")
    elif server is None:
        out.append("the bench Job has no --server (each shard would build a graph of its own)")
    else:
        u = urlsplit(server if "://" in server else f"http://{server}")
        ns = svc["metadata"].get("namespace", "default")
        names = {name_of(svc), f"{name_of(svc)}.{ns}", f"{name_of(svc)}.{ns}.svc",
                 f"{name_of(svc)}.{ns}.svc.{CLUSTER_DOMAIN}"}
        grpc = next((p for p in svc["spec"].get("ports", []) if p.get("name") == "grpc"), {})
        if u.hostname not in names:
            out.append(f"--server {server}: {u.hostname} is not the Service's DNS name ({sorted(names)[0]})")
        if u.port != grpc.get("port"):
            out.append(f"--server {server}: port {u.port} is not the Service's gRPC port {grpc.get('port')}")
        tls = "tls_cert" in srv.config
        if tls and u.scheme != "https":
            out.append(f"--server {server} is not https://, but the server serves TLS")
        scenario = value_after(words, "--scenario")
        if scenario != srv.config.get("scenario"):
            out.append(f"--scenario {scenario} is not the server's {srv.config.get('scenario')}")
        spec = pod_spec(srv.workload)
        if tls:
            ca = env_value(objs, c, "RLGP_TLS_CA")
            got = mounted_file(objs, pod_spec(job), c, ca) if not ca.startswith("!") else ca[1:]
            cert = mounted_file(objs, spec, srv.container, srv.config.get("tls_cert", "?"))
            if isinstance(got, str):
                out.append(f"bench Job RLGP_TLS_CA: {got}")
            elif not isinstance(cert, str):
                signed, san = cert_facts(ctx.openssl, cert[1], got[1])
                if not signed:
                    out.append("bench Job RLGP_TLS_CA: not the CA of the server's certificate")
                if u.hostname not in san:
                    out.append(f"the server's certificate does not name {u.hostname}, which --server dials")
        tokens = mounted_file(objs, spec, srv.container, srv.config.get("token_file", "?"))
        if not isinstance(tokens, str):
            token = env_value(objs, c, "RLGP_TOKEN")
            role = token_roles(tokens[1]).get(token)
            if role != "query":
                out.append(f"bench Job RLGP_TOKEN is not a query token of the server's token file "
                           f"({'its role is ' + role if role else 'not in the file'})")
    # The merge: exactly the shards' folders, on the same claim, suspended until they are done.
    mjob, mc, mwords = merges[0]
    mwords, problems = expanded(objs, mc, mwords)
    out += [f"merge Job: {p}" for p in problems]
    if (mjob.get("spec") or {}).get("suspend") is not True:
        out.append("the merge Job is not created suspended (it would run before the shards finish)")
    rest = mwords[mwords.index("merge") + 1:] if "merge" in mwords else []
    dirs, skip = [], False
    for w in rest:
        if skip:
            skip = False
        elif w == "--out":
            skip = True
        elif not w.startswith("-"):
            dirs.append(w)
    merged = set()
    for d in dirs:
        got = claim_path(objs, mjob, mc, d)
        if isinstance(got, str):
            out.append(f"merge Job {got}")
        else:
            merged.add(got)
    if merged != shard_dirs:
        out.append(f"the merge Job reads {sorted(merged)}, the shards write {sorted(shard_dirs)}")
    mout = value_after(mwords, "--out")
    got = claim_path(objs, mjob, mc, mout) if mout else "no --out"
    if isinstance(got, str):
        out.append(f"merge Job --out {got}")
    elif got in shard_dirs:
        out.append(f"the merge Job writes into a shard's folder {mout}")
    return out


def check_resources(objs: list[dict], ctx: Ctx) -> list[str]:
    out = []
    for w in workloads(objs):
        for c in containers(pod_spec(w)):
            where = f"{w['kind']}/{name_of(w)} container {c.get('name')}"
            res = c.get("resources") or {}
            for kind in ("cpu", "memory"):
                req = (res.get("requests") or {}).get(kind)
                lim = (res.get("limits") or {}).get(kind)
                if req is None or lim is None:
                    out.append(f"{where}: no {kind} request and limit")
                elif quantity(req) > quantity(lim):
                    out.append(f"{where}: {kind} request {req} above its limit {lim}")
            if program_of(c) == "reach-server":
                req = (res.get("requests") or {}).get("memory")
                if req is not None and quantity(req) < MEASURED_SERVER_RSS_MIB * 2**20:
                    out.append(f"{where}: memory request {req} below the measured "
                               f"{MEASURED_SERVER_RSS_MIB} MiB (BENCHMARKS.md)")
    return out


def check_network_policy(objs: list[dict], ctx: Ctx) -> list[str]:
    srv = server_of(objs)
    if srv is None:
        return ["no server to check the NetworkPolicy against"]
    svc = service_of(objs, srv)
    pods = pod_labels(srv.workload)
    pols = [p for p in of_kind(objs, "NetworkPolicy")
            if selects((p.get("spec") or {}).get("podSelector"), pods)]
    if not pols:
        return ["no NetworkPolicy selects the server's pods"]
    out = []
    opened: dict[int, list[dict]] = {}
    for pol in pols:
        spec = pol["spec"]
        if "Ingress" not in spec.get("policyTypes", []):
            out.append(f"NetworkPolicy {name_of(pol)} does not restrict Ingress")
        for rule in spec.get("ingress") or []:
            if not rule.get("from"):
                out.append(f"NetworkPolicy {name_of(pol)}: a rule open to every source")
            if not rule.get("ports"):
                out.append(f"NetworkPolicy {name_of(pol)}: a rule open on every port")
            for p in rule.get("ports") or []:
                opened.setdefault(target_number(p.get("port"), srv.container), []).extend(rule.get("from") or [])
    if svc is not None:
        exposed = {target_number(p.get("targetPort"), srv.container) for p in svc["spec"].get("ports", [])}
        if set(opened) != exposed:
            out.append(f"the NetworkPolicy opens ports {ports_text(opened)}, the Service "
                       f"exposes {ports_text(exposed)}")
    lp = port_of(srv.config.get("listen", ""))
    mp = port_of(srv.config.get("metrics_listen", ""))
    benches = [job for job, _, _ in lgp_jobs(objs, ctx, ("bench",))]
    for peer in opened.get(lp, []):
        if set(peer) != {"podSelector"}:
            out.append(f"the gRPC port is open to {sorted(peer)}, not only to pods of this namespace")
    for job in benches:
        if not any(selects(peer.get("podSelector"), pod_labels(job)) for peer in opened.get(lp, [])):
            out.append(f"the NetworkPolicy does not let the bench Job {name_of(job)}'s pods reach gRPC")
    for peer in opened.get(mp, []):
        if set(peer) != {"namespaceSelector"} or not (peer["namespaceSelector"].get("matchLabels")):
            out.append(f"the metrics port is open to {peer}, not to a monitoring namespace's label")
    return out


def check_security(objs: list[dict], ctx: Ctx) -> list[str]:
    out = []
    for w in workloads(objs):
        spec = pod_spec(w)
        psc = spec.get("securityContext") or {}
        for c in containers(spec):
            where = f"{w['kind']}/{name_of(w)} container {c.get('name')}"
            sc = {**psc, **(c.get("securityContext") or {})}
            if sc.get("runAsNonRoot") is not True:
                out.append(f"{where}: not runAsNonRoot")
            uid = sc.get("runAsUser")
            if not isinstance(uid, int) or uid == 0:
                out.append(f"{where}: runAsUser {uid} is not a non-root user")
            elif ctx.image is not None and uid != ctx.image.user:
                out.append(f"{where}: runAsUser {uid} is not the image's user {ctx.image.user}")
            if sc.get("readOnlyRootFilesystem") is not True:
                out.append(f"{where}: the root file system is not read-only")
            if sc.get("allowPrivilegeEscalation") is not False:
                out.append(f"{where}: allowPrivilegeEscalation is not false")
            if "ALL" not in ((sc.get("capabilities") or {}).get("drop") or []):
                out.append(f"{where}: capabilities are not all dropped")
            for m in c.get("volumeMounts") or []:
                vol = next((v for v in spec.get("volumes") or [] if v.get("name") == m.get("name")), {})
                if ("secret" in vol or "configMap" in vol) and not m.get("readOnly"):
                    out.append(f"{where}: {m.get('mountPath')} ({m.get('name')}) is not mounted read-only")
    return out


def check_image(objs: list[dict], ctx: Ctx) -> list[str]:
    image, out = read_image()
    if image is None:
        return out
    srv = server_of(objs)
    scenario = (srv.config.get("scenario", "") if srv else "")
    if not scenario.startswith(image.scenarios + "/"):
        out.append(f"scenario {scenario} is not in the image's {image.scenarios}")
    elif not (REPO / "scenarios" / PurePosixPath(scenario).relative_to(image.scenarios)).is_file():
        out.append(f"scenario {scenario}: the repository has no such scenario")
    for w in workloads(objs):
        for c in containers(pod_spec(w)):
            where = f"{w['kind']}/{name_of(w)} container {c.get('name')}"
            if c.get("image") != image.ref:
                out.append(f"{where}: image {c.get('image')} is not deploy/container's {image.ref}")
            cmds = [c.get("command") or []] + [
                (c.get(p) or {}).get("exec", {}).get("command") or [] for p in
                ("startupProbe", "readinessProbe", "livenessProbe")]
            for cmd in cmds:
                if cmd and str(PurePosixPath(cmd[0]).parent) != image.bin_dir:
                    out.append(f"{where}: {cmd[0]} is not in the image's {image.bin_dir}")
    return out


CHECKS = (check_commands, check_server, check_jobs, check_resources, check_network_policy,
          check_security, check_image)


def problems(objs: list[dict], ctx: Ctx) -> list[str]:
    return [p for check in CHECKS for p in check(objs, ctx)]


@pytest.fixture(scope="session")
def ctx(programs, openssl) -> Ctx:
    image, _ = read_image()
    return Ctx(programs, str(openssl), image)


# --- the rendered overlays pass ---------------------------------------------------------------


def test_there_is_an_overlay_per_required_workspace():
    missing = REQUIRED_OVERLAYS - set(OVERLAYS)
    assert not missing, f"deploy/k8s/overlays lacks {sorted(missing)}"
    for name in OVERLAYS:
        assert (REPO / "scenarios" / f"{name}.toml").is_file(), f"overlay {name}: no scenario"


@pytest.mark.parametrize("overlay", OVERLAYS)
def test_the_rendered_overlay_agrees_with_the_binaries(overlay, rendered, ctx):
    found = problems(rendered[overlay].objects, ctx)
    assert not found, "\n".join(found)


@pytest.mark.parametrize("overlay", OVERLAYS)
def test_the_image_is_deploy_containers(overlay, rendered, ctx):
    found = check_image(rendered[overlay].objects, ctx)
    assert not found, "\n".join(found)


def test_no_secret_is_committed():
    tracked = subprocess.run(["git", "ls-files", "deploy/k8s"], cwd=REPO, capture_output=True,
                             text=True, check=True).stdout.split()
    leaked = [f for f in tracked if "/secrets/" in f or f.startswith("deploy/k8s/ca/")
              or f.endswith((".key", ".pem", ".crt"))]
    assert not leaked, f"keys or tokens in git: {leaked}"
    for f in tracked:
        text = (REPO / f).read_text(errors="replace")
        assert "PRIVATE KEY-----" not in text, f"{f} holds a private key"


# --- the config passes reach-server --print-config --------------------------------------------


def host_config(config: dict, tree: Path, overlay: str, tmp: Path, **overrides) -> str:
    """The server's config with the image's paths mapped to this machine's (and ``overrides``
    set)."""
    image, problems_ = read_image()
    assert image is not None, problems_
    secrets = tree / "overlays" / overlay / "secrets"
    mapped = dict(config)
    mapped["scenario"] = str(REPO / "scenarios" /
                             PurePosixPath(config["scenario"]).relative_to(image.scenarios))
    mapped["db"] = str(tmp / "db")
    for key in ("tls_cert", "tls_key", "token_file"):
        mapped[key] = str(secrets / PurePosixPath(config[key]).name)
    mapped.update(overrides)
    return "".join(f"{k} = {toml_value(v)}\n" for k, v in mapped.items())


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise AssertionError(f"a config value this test cannot write: {v!r}")


def print_config(binary: Path, config_text: str, tmp: Path) -> subprocess.CompletedProcess:
    f = tmp / "reach-server.toml"
    f.write_text(config_text)
    return subprocess.run([str(binary), "--config", str(f), "--print-config"],
                          capture_output=True, text=True, timeout=120, env=clean_env(),
                          check=False)


@pytest.mark.parametrize("overlay", OVERLAYS)
def test_the_config_passes_print_config(overlay, rendered, programs, tmp_path):
    server = programs["reach-server"]
    missing = {"--config", "--print-config"} - server.flags()
    assert not missing, f"{server.path} has no {sorted(missing)}: the config cannot be checked"
    srv = server_of(rendered[overlay].objects)
    assert srv is not None and not srv.problems, srv.problems if srv else "no server"
    text = host_config(srv.config, rendered[overlay].tree, overlay, tmp_path)
    out = print_config(server.path, text, tmp_path)
    assert out.returncode == 0, f"--print-config refused the config:\n{text}\n{out.stderr}"
    try:
        shown = tomllib.loads(out.stdout)
    except tomllib.TOMLDecodeError as e:
        pytest.fail(f"--print-config printed no TOML ({e}):\n{out.stdout}")
    for key in ("listen", "metrics_listen", "max_library_paths", "log_format"):
        if key in srv.config:
            assert shown.get(key) == srv.config[key], f"--print-config shows {key} = {shown.get(key)!r}"
    # The same check rejects broken copies of the config.
    for broken, why in (
        (text.replace('listen = "0.0.0.0:', 'listen = "0.0.0.0.0:', 1), "a bad listen address"),
        (text + "max_library_path = 10\n", "an unknown key"),
        (text.replace(f'token_file = "', 'token_file = "/nonexistent', 1), "a missing token file"),
    ):
        bad = print_config(server.path, broken, tmp_path)
        assert bad.returncode != 0, f"--print-config accepted {why}"


# --- each check rejects a broken copy ---------------------------------------------------------


def server_c(objs):
    return server_of(objs).container


def sts(objs):
    return server_of(objs).workload


def job_c(objs, sub):
    """(job, its lgp container) of the bench Job (``("bench",)``) or the merge Job."""
    component = {("bench",): "bench", ("bench", "merge"): "merge"}[sub]
    job = next(j for j in of_kind(objs, "Job")
               if labels(j).get("app.kubernetes.io/component") == component)
    return job, next(c for c in containers(pod_spec(job)) if program_of(c) == "lgp")


def svc(objs):
    return of_kind(objs, "Service")[0]


def pol(objs):
    return of_kind(objs, "NetworkPolicy")[0]


def config_map(objs):
    return next(o for o in of_kind(objs, "ConfigMap") if "reach-server.toml" in (o.get("data") or {}))


def edit_config(objs, old, new):
    cm = config_map(objs)
    assert old in cm["data"]["reach-server.toml"]
    cm["data"]["reach-server.toml"] = cm["data"]["reach-server.toml"].replace(old, new, 1)


def bench_cm(objs, key, value):
    c = job_c(objs, ("bench",))[1]
    ref = next(e for e in c["env"] if e["name"] == {"server": "REACH_SERVER", "scenario": "SCENARIO"}[key])
    name = ref["valueFrom"]["configMapKeyRef"]["name"]
    find(objs, "ConfigMap", name)["data"][key] = value


def replace_word(words, old, new):
    assert old in words, (old, words)
    words[words.index(old)] = new


def probe_cmd(objs, probe="readinessProbe"):
    return server_c(objs)[probe]["exec"]["command"]


def set_server_secret_file(objs, key, text):
    """Replaces the file ``key`` of the server's Secret (the one holding tls.key)."""
    sec = next(o for o in of_kind(objs, "Secret") if "tls.key" in (o.get("data") or {}))
    sec["data"][key] = base64.b64encode(text.encode()).decode()


def tls_in_config_map(objs):
    """The server's TLS files from a ConfigMap of the same files instead of its Secret."""
    vol = next(v for v in pod_spec(sts(objs))["volumes"] if v["name"] == "tls")
    sec = find(objs, "Secret", vol.pop("secret")["secretName"])
    objs.append({"apiVersion": "v1", "kind": "ConfigMap", "metadata": {"name": "tls-files"},
                 "data": decoded(sec)})
    vol["configMap"] = {"name": "tls-files"}


def other_cert(objs, tree: Path) -> str:
    """A certificate signed by the test's CA that names localhost only."""
    d = tree / "ca"
    openssl = str(find_tool("openssl"))
    subprocess.run([openssl, "req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256",
                    "-nodes", "-subj", "/CN=other", "-keyout", str(d / "o.key"), "-out",
                    str(d / "o.csr")], check=True, capture_output=True)
    (d / "o.ext").write_text("subjectAltName=DNS:localhost\n")
    subprocess.run([openssl, "x509", "-req", "-in", str(d / "o.csr"), "-CA", str(d / "ca.pem"),
                    "-CAkey", str(d / "ca.key"), "-CAcreateserial", "-days", "2", "-extfile",
                    str(d / "o.ext"), "-out", str(d / "o.crt")], check=True, capture_output=True)
    return (d / "o.crt").read_text()


def admin_token(objs):
    c = server_c(objs)
    text = mounted_file(objs, pod_spec(sts(objs)), c, server_of(objs).config["token_file"])[1]
    return next(t for t, r in token_roles(text).items() if r == "admin")


def set_client_token(objs, token):
    c = job_c(objs, ("bench",))[1]
    ref = next(e for e in c["env"] if e["name"] == "RLGP_TOKEN")["valueFrom"]["secretKeyRef"]
    find(objs, "Secret", ref["name"])["data"][ref["key"]] = base64.b64encode(token.encode()).decode()


# (what is broken, how, a words of the problem it must raise)
BROKEN = [
    ("a server flag it does not take",
     lambda o, t: replace_word(server_c(o)["args"], "--config", "--conf"), "passes --conf, which `reach-server` does not take"),
    ("a probe flag it does not take",
     lambda o, t: replace_word(probe_cmd(o), "--tls-ca", "--ca"), "passes --ca, which `reach-probe` does not take"),
    ("an lgp bench flag it does not take",
     lambda o, t: replace_word(job_c(o, ("bench",))[1]["args"], "--first-seed", "--seed"),
     "passes --seed, which `lgp bench` does not take"),
    ("an lgp bench merge flag it does not take",
     lambda o, t: replace_word(job_c(o, ("bench", "merge"))[1]["args"], "--out", "--output"),
     "passes --output, which `lgp bench merge` does not take"),
    ("a program that is none of the three",
     lambda o, t: server_c(o).update(command=["/usr/local/bin/reach-srv"]), "none of"),
    ("an undefined $(VAR)",
     lambda o, t: job_c(o, ("bench",))[1].update(
         env=[e for e in job_c(o, ("bench",))[1]["env"] if e["name"] != "JOB_COMPLETION_INDEX"]),
     "$(JOB_COMPLETION_INDEX) is not a variable"),
    ("an RLGP_* variable the server does not know",
     lambda o, t: server_c(o).setdefault("env", []).append({"name": "RLGP_LISTN", "value": "x"}),
     "RLGP_LISTN"),
    ("service links on",
     lambda o, t: pod_spec(sts(o)).pop("enableServiceLinks"), "enableServiceLinks"),
    ("the kubelet's grpc probe",
     lambda o, t: server_c(o).update(livenessProbe={"grpc": {"port": 50051}}), "not an exec of reach-probe"),
    ("no startup probe", lambda o, t: server_c(o).pop("startupProbe"), "no startupProbe"),
    ("the Service's targetPort",
     lambda o, t: svc(o)["spec"]["ports"][0].update(targetPort=50052), "grpc targetPort is 50052"),
    ("the container's port",
     lambda o, t: server_c(o)["ports"][0].update(containerPort=50052), "containerPort grpc 50052"),
    ("the config's listen port",
     lambda o, t: edit_config(o, ":50051", ":50052"), "the config's port 50052"),
    ("a loopback listen", lambda o, t: edit_config(o, '"0.0.0.0:50051"', '"127.0.0.1:50051"'),
     "not every address of the pod"),
    ("the config's metrics port",
     lambda o, t: edit_config(o, ":9090", ":9091"), "metrics targetPort is 9090, the config's port 9091"),
    ("a Service port the server does not listen on",
     lambda o, t: svc(o)["spec"]["ports"].append({"name": "extra", "port": 8080, "targetPort": 8080}),
     "exposes [8080]"),
    ("the Service's selector",
     lambda o, t: svc(o)["spec"]["selector"].update({"app.kubernetes.io/name": "other"}),
     "not exactly one Service"),
    ("the StatefulSet's serviceName",
     lambda o, t: sts(o)["spec"].update(serviceName="other"), "serviceName"),
    ("two replicas", lambda o, t: sts(o)["spec"].update(replicas=2), "one replica"),
    ("the probes' port",
     lambda o, t: replace_word(probe_cmd(o), "https://localhost:50051", "https://localhost:50052"),
     "readinessProbe: --addr https://localhost:50052 is not the listen port"),
    ("a probe without TLS",
     lambda o, t: replace_word(probe_cmd(o, "livenessProbe"), "https://localhost:50051", "localhost:50051"),
     "is not https://"),
    ("the probes' CA not mounted",
     lambda o, t: replace_word(probe_cmd(o, "startupProbe"), "/etc/reach-server/tls/ca.pem", "/etc/ca.pem"),
     "startupProbe: /etc/ca.pem: nothing is mounted"),
    ("no --config", lambda o, t: server_c(o).update(args=[]), "no --config"),
    ("the config's mount",
     lambda o, t: next(m for m in server_c(o)["volumeMounts"] if m["name"] == "config").update(
         mountPath="/etc/config"), "--config /etc/reach-server/config/reach-server.toml: nothing is mounted"),
    ("the config's mount writable",
     lambda o, t: next(m for m in server_c(o)["volumeMounts"] if m["name"] == "config").pop("readOnly"),
     "is not read-only"),
    ("the db off the claim",
     lambda o, t: next(m for m in server_c(o)["volumeMounts"] if m["name"] == "db").update(
         mountPath="/var/lib/other"), "is not on the claim's volume"),
    ("the db at another path",
     lambda o, t: edit_config(o, '"/var/lib/reach-server/db"', '"/tmp/db"'), "db /tmp/db is not on the claim"),
    ("no claim", lambda o, t: sts(o)["spec"].pop("volumeClaimTemplates"), "no volumeClaimTemplates"),
    ("the Secret mounted elsewhere",
     lambda o, t: next(m for m in server_c(o)["volumeMounts"] if m["name"] == "tls").update(
         mountPath="/etc/tls"), "tls_cert /etc/reach-server/tls/tls.crt: nothing is mounted"),
    ("a key the Secret lacks",
     lambda o, t: next(s for s in of_kind(o, "Secret") if "tls.key" in s["data"])["data"].pop("tls.key"),
     "has no key tls.key"),
    ("the key in a ConfigMap",
     lambda o, t: tls_in_config_map(o), "tls_key /etc/reach-server/tls/tls.key comes from a ConfigMap"),
    ("a certificate without the Service's name",
     lambda o, t: set_server_secret_file(o, "tls.crt", other_cert(o, t)), "does not name its Service"),
    ("a certificate from another CA",
     lambda o, t: set_server_secret_file(o, "ca.pem", other_cert(o, t)), "not signed by"),
    ("--server another host",
     lambda o, t: bench_cm(o, "server", "https://reach-server.rlgp.svc:50051"),
     "is not the Service's DNS name"),
    ("--server another port",
     lambda o, t: bench_cm(o, "server", "https://" + name_of(svc(o)) + ":50052"), "port 50052 is not"),
    ("--server in plaintext",
     lambda o, t: bench_cm(o, "server", "http://" + name_of(svc(o)) + ":50051"), "is not https://"),
    ("--scenario another workspace's",
     lambda o, t: bench_cm(o, "scenario", "/srv/rlgp/scenarios/room.toml"), "is not the server's"),
    ("--shard against completions",
     lambda o, t: job_c(o, ("bench",))[0]["spec"].update(completions=5), "(the Job's completions)"),
    ("--shard of a fixed shard",
     lambda o, t: replace_word(job_c(o, ("bench",))[1]["args"], f"{INDEX}/4", "0/4"), "--shard '0/4'"),
    ("a Job that is not Indexed",
     lambda o, t: job_c(o, ("bench",))[0]["spec"].pop("completionMode"), "is not Indexed"),
    ("one folder for all shards",
     lambda o, t: replace_word(job_c(o, ("bench",))[1]["args"], f"/var/lib/lgp/bench/shard-{INDEX}",
                               "/var/lib/lgp/bench/all"), "not one folder per shard"),
    ("results on a ReadWriteOnce claim",
     lambda o, t: of_kind(o, "PersistentVolumeClaim")[0]["spec"].update(accessModes=["ReadWriteOnce"]),
     "is not ReadWriteMany"),
    ("the merge missing a shard",
     lambda o, t: job_c(o, ("bench", "merge"))[1]["args"].remove("/var/lib/lgp/bench/shard-3"),
     "the merge Job reads"),
    ("the merge on another claim",
     lambda o, t: pod_spec(job_c(o, ("bench", "merge"))[0])["volumes"][0].update(
         persistentVolumeClaim={"claimName": "other"}), "no PersistentVolumeClaim other"),
    ("the merge not suspended",
     lambda o, t: job_c(o, ("bench", "merge"))[0]["spec"].pop("suspend"), "merge Job is not created suspended"),
    ("the bench not suspended",
     lambda o, t: job_c(o, ("bench",))[0]["spec"].update(suspend=False), "bench Job is not created suspended"),
    ("the client's CA not mounted",
     lambda o, t: next(e for e in job_c(o, ("bench",))[1]["env"] if e["name"] == "RLGP_TLS_CA").update(
         value="/etc/ca.pem"), "RLGP_TLS_CA: /etc/ca.pem: nothing is mounted"),
    ("the admin token for the bench",
     lambda o, t: set_client_token(o, admin_token(o)), "its role is admin"),
    ("a token the server does not know",
     lambda o, t: set_client_token(o, "f" * 64), "not in the file"),
    ("no resources",
     lambda o, t: job_c(o, ("bench", "merge"))[1].pop("resources"), "no cpu request and limit"),
    ("a request above its limit",
     lambda o, t: server_c(o)["resources"]["requests"].update(memory="1Gi"), "memory request 1Gi above"),
    ("a server request below the measured memory",
     lambda o, t: server_c(o)["resources"]["requests"].update(memory="64Mi"), "below the measured"),
    ("a NetworkPolicy selecting other pods",
     lambda o, t: pol(o)["spec"]["podSelector"]["matchLabels"].update({"app.kubernetes.io/name": "x"}),
     "no NetworkPolicy selects"),
    ("a NetworkPolicy opening another port",
     lambda o, t: pol(o)["spec"]["ingress"][1]["ports"].append({"port": 8080, "protocol": "TCP"}),
     "opens ports [8080, 9090, 50051]"),
    ("a NetworkPolicy without the metrics port",
     lambda o, t: pol(o)["spec"]["ingress"].pop(1), "opens ports [50051]"),
    ("gRPC open to every source",
     lambda o, t: pol(o)["spec"]["ingress"][0].pop("from"), "a rule open to every source"),
    ("gRPC open to a namespace",
     lambda o, t: pol(o)["spec"]["ingress"][0]["from"].append({"namespaceSelector": {}}),
     "not only to pods of this namespace"),
    ("bench pods without the client label",
     lambda o, t: job_c(o, ("bench",))[0]["spec"]["template"]["metadata"]["labels"].pop("r-lgp/reach-client"),
     "does not let the bench Job"),
    ("metrics open to pods",
     lambda o, t: pol(o)["spec"]["ingress"][1]["from"].append({"podSelector": {}}),
     "not to a monitoring namespace"),
    ("running as root",
     lambda o, t: pod_spec(sts(o))["securityContext"].update(runAsUser=0, runAsNonRoot=False),
     "not runAsNonRoot"),
    ("another user than the image's",
     lambda o, t: pod_spec(job_c(o, ("bench",))[0])["securityContext"].update(runAsUser=1000),
     "is not the image's user"),
    ("a writable root file system",
     lambda o, t: server_c(o)["securityContext"].update(readOnlyRootFilesystem=False),
     "root file system is not read-only"),
    ("privilege escalation",
     lambda o, t: job_c(o, ("bench", "merge"))[1]["securityContext"].pop("allowPrivilegeEscalation"),
     "allowPrivilegeEscalation"),
    ("a writable Secret mount",
     lambda o, t: next(m for m in job_c(o, ("bench",))[1]["volumeMounts"] if m["name"] == "client").pop(
         "readOnly"), "/etc/r-lgp/client (client) is not mounted read-only"),
    ("another image",
     lambda o, t: job_c(o, ("bench",))[1].update(image="localhost/rlgp:latest"), "is not deploy/container's"),
    ("a binary elsewhere",
     lambda o, t: server_c(o).update(command=["/usr/bin/reach-server"]), "is not in the image's"),
    ("a scenario the image does not hold",
     lambda o, t: edit_config(o, "/srv/rlgp/scenarios/", "/opt/scenarios/"), "is not in the image's"),
]

@pytest.mark.parametrize("overlay", OVERLAYS)
@pytest.mark.parametrize("case", BROKEN, ids=[b[0] for b in BROKEN])
def test_each_check_rejects_a_broken_copy(case, overlay, rendered, ctx):
    what, breaks, expected = case
    objs = copy.deepcopy(rendered[overlay].objects)
    breaks(objs, rendered[overlay].tree)
    found = problems(objs, ctx)
    assert any(expected in p for p in found), (
        f"{what}: no problem says {expected!r}; found:\n" + "\n".join(found)
    )


# --- the probe and the metrics endpoint against a real server ---------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def host_probe(cmd: list[str], probe_bin: Path, secrets: Path, port: int, host: str | None = None):
    """A probe's command as this machine runs it: the binary built here, the test's CA, the
    server's port on this machine (the probe's scheme and host kept unless ``host``)."""
    words = list(cmd[1:])
    i = words.index("--addr") + 1
    u = urlsplit(words[i])
    words[i] = f"{u.scheme}://{host or u.hostname}:{port}"
    if "--tls-ca" in words:
        j = words.index("--tls-ca") + 1
        words[j] = str(secrets / PurePosixPath(words[j]).name)
    return [str(probe_bin), *words]


@pytest.mark.parametrize("overlay", OVERLAYS)
def test_the_probes_find_the_server_serving_over_tls(overlay, rendered, programs, tmp_path):
    """The server started from the overlay's config (ports on loopback), then each probe's own
    command: SERVING over TLS with the CA of the Secret; the metrics endpoint answers. A name
    the certificate lacks, or plaintext, is refused by the same probe."""
    server, probe = programs["reach-server"], programs["reach-probe"]
    srv = server_of(rendered[overlay].objects)
    assert srv is not None and not srv.problems, srv.problems if srv else "no server"
    secrets = rendered[overlay].tree / "overlays" / overlay / "secrets"
    port, mport = free_port(), free_port()
    config = tmp_path / "reach-server.toml"
    config.write_text(host_config(srv.config, rendered[overlay].tree, overlay, tmp_path,
                                  listen=f"127.0.0.1:{port}", metrics_listen=f"127.0.0.1:{mport}"))
    log = (tmp_path / "server.log").open("w")
    proc = subprocess.Popen([str(server.path), "--config", str(config)], stdout=subprocess.PIPE,
                            stderr=log, text=True, env=clean_env())
    try:
        line = proc.stdout.readline()
        assert line.startswith("listening on"), f"the server printed {line!r}: {(tmp_path / 'server.log').read_text()}"
        probes = {p: (srv.container[p]["exec"]["command"]) for p in
                  ("startupProbe", "readinessProbe", "livenessProbe")}
        deadline = time.monotonic() + 300
        while True:
            r = subprocess.run(host_probe(probes["startupProbe"], probe.path, secrets, port),
                               capture_output=True, text=True, env=clean_env(), check=False)
            if r.returncode == 0:
                break
            assert time.monotonic() < deadline, f"never SERVING: {r.stderr}"
            time.sleep(1)
        for name, cmd in probes.items():
            r = subprocess.run(host_probe(cmd, probe.path, secrets, port), capture_output=True,
                               text=True, env=clean_env(), check=False)
            assert r.returncode == 0, f"{name}: {r.stderr}"
        for why, cmd in (
            ("a name the certificate lacks",
             host_probe(probes["readinessProbe"], probe.path, secrets, port, host="127.0.0.2")),
            ("plaintext", [str(probe.path), "--addr", f"http://127.0.0.1:{port}", "--timeout", "5"]),
        ):
            r = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), check=False)
            assert r.returncode != 0, f"the probe found {why} SERVING"
        url = f"http://127.0.0.1:{mport}/metrics"
        try:
            with urllib.request.urlopen(url, timeout=10) as resp:
                body = resp.read().decode()
        except OSError as e:
            pytest.fail(f"metrics_listen: {url} does not answer ({e}); {server.path} was given "
                        f"metrics_listen = \"127.0.0.1:{mport}\"")
        assert resp.status == 200 and "# TYPE" in body, body[:500]
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            rc = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
        log.close()
    assert rc == 0, f"SIGTERM: exit {rc}: {(tmp_path / 'server.log').read_text()[-2000:]}"
