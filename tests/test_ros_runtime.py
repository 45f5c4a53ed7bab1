"""Tests of flutter_sim.ros_runtime: domain leases, child environments, transports, node shutdown."""
import contextlib
import fcntl
import os
import selectors
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import textwrap
import time

import pytest

from conftest import smoke_command, smoke_records
from flutter_sim import ros_runtime
from flutter_sim.errors import InputError
from flutter_sim.ros_runtime import (
    DOMAIN_IDS,
    INHERITED_DOMAIN_VARIABLE,
    LOCK_DIR_VARIABLE,
    isolated_domain,
    lease_domain,
    project_paths,
    ros_environment,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHUTDOWN_LIMIT_S = 2.0

# A node that prints "spinning" from its first timer callback; argv selects what it does.
NODE_SCRIPT = textwrap.dedent(
    """
    import sys, time
    from flutter_sim.errors import InputError
    from flutter_sim.ros.common import ShutdownRequested, run_node

    def factory(args):
        from rclpy.node import Node
        if args == ["bad-input"]:
            raise InputError("scenario.yaml: speed_ratio must be positive, got -1")
        if args == ["slow-construction"]:
            print("constructing", flush=True)
            while True:  # a long model build in Python
                sum(range(10000))
        node = Node("test_spinner")
        ticks = []

        def tick():
            ticks.append(None)
            if len(ticks) == 1:
                print("spinning", flush=True)
            if args == ["end-itself"] and len(ticks) == 3:
                raise ShutdownRequested(3, "scenario over")

        node.create_timer(0.02, tick)
        return node

    sys.exit(run_node(factory, ["test_spinner"] + sys.argv[1:]))
    """
)


def wait_for_line(child, text, timeout_s=20.0):
    """Read the child's stdout until a line containing `text`; fail on timeout or exit."""
    deadline = time.monotonic() + timeout_s
    with selectors.DefaultSelector() as selector:
        selector.register(child.stdout, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if selector.select(timeout=deadline - time.monotonic()):
                line = child.stdout.readline()
                if text in line:
                    return
                if not line:
                    break
    pytest.fail(f"child never printed {text!r} (exit status {child.poll()}, stderr: {child.stderr.read() if child.poll() is not None else ''})")


def stop_time(child, sig):
    """Send `sig` and return (seconds until exit, exit status); kill after the limit."""
    start = time.monotonic()
    child.send_signal(sig)
    try:
        status = child.wait(timeout=SHUTDOWN_LIMIT_S + 3.0)
    except subprocess.TimeoutExpired:
        child.kill()
        pytest.fail(f"node did not exit within {SHUTDOWN_LIMIT_S + 3.0} s of signal {sig}")
    return time.monotonic() - start, status


def test_ros_environment_isolates_and_completes_paths():
    base = {"PATH": "/usr/bin", "PYTHONPATH": "/elsewhere", "ROS_STATIC_PEERS": "10.0.0.2", "HOME": "/home/u"}
    env = ros_environment(17, base_env=base, root=ROOT)
    paths = project_paths(ROOT)
    assert env["ROS_DOMAIN_ID"] == "17"
    assert env[INHERITED_DOMAIN_VARIABLE] == "17"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == paths.dds_profile and os.path.isfile(paths.dds_profile)
    assert env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    assert "ROS_STATIC_PEERS" not in env
    assert env["HOME"] == "/home/u"
    python_path = env["PYTHONPATH"].split(os.pathsep)
    assert python_path[:2] == [os.path.join(ROOT, "src", "flutter_sim"), os.path.join(ROOT, "src", "flutter_controller")]
    assert python_path[-1] == "/elsewhere"
    assert env["LD_LIBRARY_PATH"].split(os.pathsep)[0] == os.path.join(paths.flutter_msgs_prefix, "lib")
    assert env["PATH"].split(os.pathsep)[0] == os.path.join(ROOT, ".venv", "bin")
    assert env["AMENT_PREFIX_PATH"].split(os.pathsep)[-1] == paths.venv
    assert base == {"PATH": "/usr/bin", "PYTHONPATH": "/elsewhere", "ROS_STATIC_PEERS": "10.0.0.2", "HOME": "/home/u"}


@pytest.mark.parametrize("bad", [0, 102, -1, "x", None])
def test_invalid_domain_ids_are_rejected(bad):
    with pytest.raises(InputError, match="domain"):
        ros_environment(bad, base_env={}, root=ROOT)


def test_leases_are_exclusive_until_released(tmp_path, monkeypatch):
    monkeypatch.setenv(LOCK_DIR_VARIABLE, str(tmp_path))
    leases = [lease_domain(environ={}) for _ in DOMAIN_IDS]
    try:
        assert sorted(lease.domain_id for lease in leases) == list(DOMAIN_IDS)
        with pytest.raises(InputError, match="all ROS domain ids"):
            lease_domain(environ={})
        freed = leases.pop(5)
        freed.release()
        again = lease_domain(environ={})
        leases.append(again)
        assert again.domain_id == freed.domain_id
    finally:
        for lease in leases:
            lease.release()


def test_another_process_gets_the_only_free_domain(tmp_path, monkeypatch):
    monkeypatch.setenv(LOCK_DIR_VARIABLE, str(tmp_path))
    leases = [lease_domain(environ={}) for _ in range(len(DOMAIN_IDS) - 1)]
    try:
        free = set(DOMAIN_IDS) - {lease.domain_id for lease in leases}
        env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src", "flutter_sim"))
        env.pop(INHERITED_DOMAIN_VARIABLE, None)
        out = subprocess.run(
            [sys.executable, "-c", "from flutter_sim.ros_runtime import lease_domain; print(lease_domain().domain_id)"],
            env=env, capture_output=True, text=True, timeout=30, check=True,
        ).stdout
        assert {int(out)} == free
    finally:
        for lease in leases:
            lease.release()


def test_inherited_domain_is_reused_not_leased():
    lease = lease_domain(environ={INHERITED_DOMAIN_VARIABLE: "42"})
    assert (lease.domain_id, lease.inherited) == (42, True)
    with pytest.raises(InputError, match=INHERITED_DOMAIN_VARIABLE):
        lease_domain(environ={INHERITED_DOMAIN_VARIABLE: "500"})


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_spinning_node_exits_zero_soon_after_signal(sig, ros_env, spawn):
    child = spawn([sys.executable, "-c", NODE_SCRIPT], env=ros_env)
    wait_for_line(child, "spinning")
    elapsed, status = stop_time(child, sig)
    assert status == 0, child.stderr.read()
    assert elapsed < SHUTDOWN_LIMIT_S


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_during_node_construction_exits_zero(sig, ros_env, spawn):
    child = spawn([sys.executable, "-c", NODE_SCRIPT, "slow-construction"], env=ros_env)
    wait_for_line(child, "constructing")
    elapsed, status = stop_time(child, sig)
    assert status == 0, child.stderr.read()
    assert elapsed < SHUTDOWN_LIMIT_S


def test_node_can_end_its_own_spin_with_a_status(ros_env):
    done = subprocess.run([sys.executable, "-c", NODE_SCRIPT, "end-itself"], env=ros_env,
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 3
    assert "scenario over" in done.stderr


def test_bad_input_in_node_is_one_line_exit_2(ros_env):
    done = subprocess.run([sys.executable, "-c", NODE_SCRIPT, "bad-input"], env=ros_env,
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert done.stderr.strip() == "test_spinner: error: scenario.yaml: speed_ratio must be positive, got -1"


def test_concurrent_runs_on_different_domains_do_not_cross_talk(ros_env, spawn):
    # Both runs use the same topics at the same time; only the domain keeps them apart.
    with isolated_domain(fresh=True) as other_domain:
        assert other_domain != int(ros_env["ROS_DOMAIN_ID"])
        runs = {"run-a": ros_env, "run-b": ros_environment(other_domain, root=ROOT)}
        subscribers = {}
        for label, env in runs.items():
            subscribers[label] = spawn(smoke_command("subscriber", label), env=env)
        publishers = [spawn(smoke_command("publisher", label), env=env) for label, env in runs.items()]
        for label, subscriber in subscribers.items():
            records = smoke_records(subscriber)
            assert len(records) == 3 * 4
            frames = {record["fields"]["header"]["frame_id"] for record in records}
            assert frames == {f"{label}/section"}
        for publisher in publishers:
            smoke_records(publisher)


def test_launcher_exec_keeps_the_lease_and_the_environment(tmp_path):
    # What scripts/flutter does: lease, then exec the command, which must still hold the lock.
    check = textwrap.dedent(
        """
        import fcntl, os
        path = os.path.join(os.environ["FLUTTER_DOMAIN_LOCK_DIR"], f"domain-{os.environ['ROS_DOMAIN_ID']}.lock")
        fd = os.open(path, os.O_RDWR)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            print("free")
        except BlockingIOError:
            print("held", os.environ["ROS_DOMAIN_ID"], os.environ["FLUTTER_ROS_DOMAIN_ID"],
                  os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"])
        """
    )
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src", "flutter_sim"), **{LOCK_DIR_VARIABLE: str(tmp_path)})
    env.pop(INHERITED_DOMAIN_VARIABLE, None)
    out = subprocess.run([sys.executable, "-m", "flutter_sim.ros_runtime", sys.executable, "-c", check],
                         env=env, capture_output=True, text=True, timeout=30, check=True).stdout.split()
    assert out[0] == "held"
    assert out[1] == out[2] and int(out[1]) in DOMAIN_IDS
    assert out[3] == "SYSTEM_DEFAULT"


# ---- only the loop on the loop: environment allow-list, loopback transports, private leases ----

HOSTILE_PROFILE = textwrap.dedent(
    """\
    <?xml version="1.0" encoding="UTF-8"?>
    <dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
      <participant profile_name="everywhere" is_default_profile="true">
        <rtps><useBuiltinTransports>true</useBuiltinTransports></rtps>
      </participant>
    </profiles></dds>
    """
)
# What a caller may have set that would undo the loopback transports, the domain or the RMW.
LEAKY_CALLER = {
    "FASTRTPS_DEFAULT_PROFILES_FILE": "/tmp/everywhere.xml", "FASTDDS_DEFAULT_PROFILES_FILE": "/tmp/x.xml",
    "FASTDDS_BUILTIN_TRANSPORTS": "DEFAULT", "FASTDDS_ENVIRONMENT_FILE": "/tmp/env.json",
    "RMW_FASTRTPS_USE_QOS_FROM_XML": "1", "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp", "CYCLONEDDS_URI": "x",
    "ROS_LOCALHOST_ONLY": "0", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": "192.0.2.77",
    "ROS_DISCOVERY_SERVER": "192.0.2.77:11811", "ROS_DOMAIN_ID": "0", "ROS_SECURITY_ENABLE": "false",
    "SKIP_DEFAULT_XML_FILE": "0", "LD_PRELOAD": "/tmp/hook.so", "AMENT_PREFIX_PATH": "/opt/ros/jazzy",
}


def test_child_environment_is_an_allow_list_of_the_callers():
    kept = {"HOME": "/home/u", "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8", "TMPDIR": "/tmp/u",
            "FLUTTER_CACHE_DIR": "/tmp/cache", "PYTHONPATH": "/mine"}
    env = ros_environment(17, base_env={**LEAKY_CALLER, **kept, "UNRELATED": "1"}, root=ROOT)
    project_set = {"PYTHONPATH", "LD_LIBRARY_PATH", "AMENT_PREFIX_PATH", "PATH", "_ROS_WHEELS_BOOTSTRAP_COMPLETE",
                   "ROS_DOMAIN_ID", INHERITED_DOMAIN_VARIABLE, "RMW_IMPLEMENTATION", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                   "FASTRTPS_DEFAULT_PROFILES_FILE", "SKIP_DEFAULT_XML_FILE", "OPENBLAS_NUM_THREADS"}
    assert set(env) == set(kept) | project_set
    assert {name: env[name] for name in kept if name != "PYTHONPATH"} == {k: v for k, v in kept.items() if k != "PYTHONPATH"}
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == project_paths(ROOT).dds_profile
    assert (env["SKIP_DEFAULT_XML_FILE"], env["ROS_DOMAIN_ID"], env["RMW_IMPLEMENTATION"]) == ("1", "17", "rmw_fastrtps_cpp")
    assert env["AMENT_PREFIX_PATH"].split(os.pathsep)[-1] == project_paths(ROOT).venv  # the caller's /opt/ros is gone
    assert env["OPENBLAS_NUM_THREADS"] == "1"
    # A caller's own thread count is kept (every process of the run then shares it).
    assert ros_environment(17, base_env={"OPENBLAS_NUM_THREADS": "2"}, root=ROOT)["OPENBLAS_NUM_THREADS"] == "2"


def _socket_inodes(pid):
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        with contextlib.suppress(OSError):
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
            if target.startswith("socket:["):
                inodes.add(int(target[8:-1]))
    return inodes


def _local_address(hex_address):
    """/proc/net/{udp,tcp}[6] local address column -> (ip text, port)."""
    address, port = hex_address.split(":")
    raw = bytes.fromhex(address)
    # The kernel prints the address as 32-bit words in host (little-endian) order.
    raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    family = socket.AF_INET if len(raw) == 4 else socket.AF_INET6
    return socket.inet_ntop(family, raw), int(port, 16)


def ip_sockets(pid):
    """(protocol, local ip, port) of every IPv4/IPv6 socket the process has open."""
    inodes = _socket_inodes(pid)
    found = []
    for protocol in ("udp", "udp6", "tcp", "tcp6", "raw", "raw6"):
        with open(f"/proc/{pid}/net/{protocol}") as table:
            next(table)
            for line in table:
                fields = line.split()
                if int(fields[9]) in inodes:
                    found.append((protocol, *_local_address(fields[1])))
    return found


TALKER = textwrap.dedent(
    """
    import sys, time, rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("probe_" + sys.argv[1])
    if sys.argv[1] == "talker":
        pub = node.create_publisher(String, "/probe", 10)
        while True:
            pub.publish(String(data="hello"))
            rclpy.spin_once(node, timeout_sec=0.05)
    else:
        def heard(message):
            print("heard", message.data, flush=True)
        node.create_subscription(String, "/probe", heard, 10)
        while True:
            rclpy.spin_once(node, timeout_sec=0.05)
    """
)


def test_node_sockets_are_bound_to_loopback_only_whatever_the_caller_set(tmp_path, spawn):
    # A caller whose environment and working directory both ask Fast DDS for every interface.
    (tmp_path / "everywhere.xml").write_text(HOSTILE_PROFILE)
    (tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml").write_text(HOSTILE_PROFILE)
    caller = {**os.environ, **LEAKY_CALLER, "FASTRTPS_DEFAULT_PROFILES_FILE": str(tmp_path / "everywhere.xml")}
    caller.pop("LD_PRELOAD")
    with isolated_domain(fresh=True) as domain_id:
        env = ros_environment(domain_id, base_env=caller, root=ROOT)
        listener = spawn([sys.executable, "-c", TALKER, "listener"], env=env, cwd=tmp_path)
        talker = spawn([sys.executable, "-c", TALKER, "talker"], env=env, cwd=tmp_path)
        wait_for_line(listener, "heard hello")  # the transports carry data, discovery works
        for child in (listener, talker):
            sockets = ip_sockets(child.pid)
            assert any(protocol == "udp" for protocol, _, _ in sockets), sockets  # not vacuous
            assert [s for s in sockets if s[1] != "127.0.0.1"] == [], sockets


def test_lock_directory_is_private_to_the_user(tmp_path, monkeypatch):
    monkeypatch.delenv(LOCK_DIR_VARIABLE, raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    with lease_domain(environ={}) as lease:
        directory = tmp_path / f"flutter_ros_domains-{os.getuid()}"
        info = directory.stat()
        assert stat.S_IMODE(info.st_mode) == 0o700 and info.st_uid == os.getuid()
        lock = directory / f"domain-{lease.domain_id}.lock"
        assert stat.S_IMODE(lock.stat().st_mode) & 0o077 == 0
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o1777)  # what the locks lived in before: anyone could create and hold them
    monkeypatch.setenv(LOCK_DIR_VARIABLE, str(shared))
    with pytest.raises(InputError, match=r"domain lock directory .*shared is open to other users \(mode 1777"):
        lease_domain(environ={})


def test_locks_held_in_the_shared_directory_do_not_block_our_runs(tmp_path, monkeypatch):
    # Another user holding every lock of the old shared directory <tmp>/flutter_ros_domains.
    monkeypatch.delenv(LOCK_DIR_VARIABLE, raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    shared = tmp_path / "flutter_ros_domains"
    shared.mkdir(mode=0o1777)
    held = []
    try:
        for domain_id in DOMAIN_IDS:
            fd = os.open(shared / f"domain-{domain_id}.lock", os.O_RDONLY | os.O_CREAT, 0o644)
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            held.append(fd)
        with lease_domain(environ={}) as lease:
            assert lease.domain_id in DOMAIN_IDS and not lease.inherited
    finally:
        for fd in held:
            os.close(fd)


def test_a_domain_with_someone_elses_participant_is_passed_over(tmp_path, monkeypatch):
    monkeypatch.setenv(LOCK_DIR_VARIABLE, str(tmp_path))
    # Stand in for other users' participants: hold each domain's first participant port.
    ports = {}
    for domain_id in DOMAIN_IDS:
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind(("127.0.0.1", 7400 + 250 * domain_id + 10))
        except OSError:  # a real participant is there already
            probe.close()
            continue
        ports[domain_id] = probe
    try:
        free = sorted(ports)[len(ports) // 2]
        ports.pop(free).close()
        with lease_domain(environ={}) as lease:
            assert lease.domain_id == free
        with lease_domain(environ={}) as lease:  # none left without one: still a lease, not a failure
            assert lease.domain_id in DOMAIN_IDS
    finally:
        for probe in ports.values():
            probe.close()


def test_fast_dds_in_the_wheels_has_no_dds_security(tmp_path, ros_env):
    # README states that authenticated/encrypted runs are not offered because of this.
    (tmp_path / "keystore" / "enclaves").mkdir(parents=True)
    env = dict(ros_env, ROS_SECURITY_ENABLE="true", ROS_SECURITY_STRATEGY="Enforce",
               ROS_SECURITY_KEYSTORE=str(tmp_path / "keystore"))
    done = subprocess.run([sys.executable, "-c", "import rclpy; rclpy.init(); rclpy.create_node('secure')"],
                          env=env, capture_output=True, text=True, timeout=30)
    assert done.returncode != 0
    assert "This Fast DDS version doesn't have the security libraries" in done.stderr


def test_runs_of_earlier_versions_in_the_shared_directory_are_kept_off_our_domain(tmp_path, monkeypatch):
    monkeypatch.delenv(LOCK_DIR_VARIABLE, raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    shared = tmp_path / "flutter_ros_domains"
    shared.mkdir(mode=0o1777)
    held = {}
    try:
        for domain_id in DOMAIN_IDS:  # an earlier version's runs hold every id but one
            fd = os.open(shared / f"domain-{domain_id}.lock", os.O_RDONLY | os.O_CREAT, 0o644)
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            held[domain_id] = fd
        free = next(d for d in sorted(held)[40:] if not ros_runtime._domain_in_use(d))  # no live participant
        os.close(held.pop(free))
        with lease_domain(environ={}) as lease:
            assert lease.domain_id == free
            # and it is locked there too, so an earlier version's run does not draw it
            fd = os.open(shared / f"domain-{free}.lock", os.O_RDONLY)
            try:
                with pytest.raises(BlockingIOError):
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            finally:
                os.close(fd)
    finally:
        for fd in held.values():
            os.close(fd)


def _stranger_profile(tmp_path, participant_id, announces_to_the_peer_list):
    """The project's profile for a participant that takes `participant_id` (outside the peer
    list, ids 0-7); with `announces_to_the_peer_list` False it has no initial peers of its own
    (what a participant relying on multicast discovery looks like on loopback)."""
    with open(project_paths(ROOT).dds_profile, encoding="utf-8") as file:
        profile = file.read()
    profile = profile.replace("<rtps>", f"<rtps>\n        <participantID>{participant_id}</participantID>", 1)
    if not announces_to_the_peer_list:
        start, end = profile.index("<initialPeersList>"), profile.index("</initialPeersList>")
        profile = profile[:start] + profile[end + len("</initialPeersList>"):]
    path = tmp_path / f"participant{participant_id}.xml"
    path.write_text(profile)
    return str(path)


def _heard_within(child, text, timeout_s):
    with selectors.DefaultSelector() as selector:
        selector.register(child.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if selector.select(timeout=deadline - time.monotonic()):
                line = child.stdout.readline()
                if text in line:
                    return True
                if not line:
                    return False
    return False


def test_discovery_reaches_only_the_peer_list_of_the_domain(tmp_path, ros_env, spawn):
    talker = spawn([sys.executable, "-c", TALKER, "talker"], env=ros_env)
    # Control: a participant at id 20 that announces itself to the peer list (ids 0-7) finds
    # the talker and hears it (the talker answers the participant that contacted it).
    known = spawn([sys.executable, "-c", TALKER, "listener"],
                  env=dict(ros_env, FASTRTPS_DEFAULT_PROFILES_FILE=_stranger_profile(tmp_path, 20, True)))
    wait_for_line(known, "heard hello")
    # The same participant (id 21) without initial peers: the project's participants announce
    # only to ids 0-7 (the profile's maxInitialPeersRange), never to 21, so nothing is discovered
    # (with the former range of 32 the talker's announcements reached it). Waited over one
    # periodic announcement (3 s) beyond the initial burst.
    stranger = spawn([sys.executable, "-c", TALKER, "listener"],
                     env=dict(ros_env, FASTRTPS_DEFAULT_PROFILES_FILE=_stranger_profile(tmp_path, 21, False)))
    assert not _heard_within(stranger, "heard hello", 4.5)
    assert stranger.poll() is None and talker.poll() is None  # both alive: silence is discovery, not a crash
