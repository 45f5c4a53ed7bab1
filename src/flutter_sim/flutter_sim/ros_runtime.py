"""ROS 2 runtime helpers: isolated DDS domains and child-process environments (no rclpy).

The nodes' main loop (``run_node``) and every other rclpy helper live in :mod:`flutter_sim.ros`.

Isolation
    Every process the project starts runs on a per-run ``ROS_DOMAIN_ID``, so concurrent runs on
    one machine do not see each other, and with the project's Fast DDS profile
    (``fastdds_loopback.xml``: shared memory and UDP on 127.0.0.1 only, no multicast), so no DDS
    socket is bound to an address another machine can reach. A run *leases* a domain id: an
    exclusive, non-blocking ``flock`` on ``<lock dir>/domain-<id>.lock`` held for the run's
    lifetime. The kernel drops the lock when the holder dies, so a killed run never leaves a
    stale lease. The lock directory is private to the user (mode 0700, checked), so another
    user can neither block nor fake our leases; since other users' runs lock elsewhere, an id
    on which one of the first 32 DDS participant ports on 127.0.0.1 is taken (someone's
    participant already lives on that domain), or whose lock in the shared directory of
    earlier versions is held, is passed over while another id is free. Children get
    ``FLUTTER_ROS_DOMAIN_ID`` in their environment (see :func:`ros_environment`); a process that
    finds it reuses its parent's domain instead of leasing a new one, so a whole process tree
    shares one domain.

Environment
    :func:`ros_environment` is the single source of truth for a child's environment (paths of
    the source packages, the built workspace and the venv's ROS libraries, the DDS settings). It
    is built from an allow-list of the caller's variables (:data:`INHERITED_VARIABLES`,
    :data:`INHERITED_PREFIXES`), never inherited wholesale: a caller's ``FASTRTPS_*``,
    ``FASTDDS_*``, ``RMW_*``, ``ROS_*`` or ``CYCLONEDDS_*`` setting would otherwise undo the
    loopback transports or the domain. ``scripts/flutter`` goes through
    ``python -m flutter_sim.ros_runtime`` to get the same one.

"""
import contextlib
import errno
import fcntl
import glob
import os
import random
import socket
import stat
import sys
import tempfile
from dataclasses import dataclass

from flutter_sim.errors import InputError

#: Domain ids a run may lease. 0 (everyone's default) is excluded; 101 is the highest id for
#: which Fast DDS's default port mapping stays clear of the ephemeral port range on Linux.
DOMAIN_IDS = range(1, 102)
#: Set in children's environments: the domain the parent leased (the parent holds the lock).
INHERITED_DOMAIN_VARIABLE = "FLUTTER_ROS_DOMAIN_ID"
#: Overrides the directory of the domain lock files (default: ``<tmp>/flutter_ros_domains-<uid>``).
LOCK_DIR_VARIABLE = "FLUTTER_DOMAIN_LOCK_DIR"
#: Overrides the project root (default: derived from this file's location in the source tree).
ROOT_VARIABLE = "FLUTTER_ROOT"
RMW_IMPLEMENTATION = "rmw_fastrtps_cpp"
#: OpenBLAS threads of every project process unless the caller sets ``OPENBLAS_NUM_THREADS``
#: (see :func:`ros_environment`).
BLAS_THREADS = 1
#: Caller's variables a child keeps (values unchanged; PATH, PYTHONPATH and LD_LIBRARY_PATH get
#: the project's entries in front). Everything else, DDS and ROS settings above all, is dropped.
INHERITED_VARIABLES = frozenset({
    "HOME", "USER", "LOGNAME", "SHELL", "PATH", "PYTHONPATH", "LD_LIBRARY_PATH", "TMPDIR", "TEMP", "TMP",
    "LANG", "LANGUAGE", "TZ", "TERM", "COLORTERM", "NO_COLOR", "COLUMNS", "LINES", "DISPLAY", "CI",
    "VIRTUAL_ENV", "PYTHONUNBUFFERED", "PYTHONDONTWRITEBYTECODE", "PYTHONHASHSEED", "PYTHONWARNINGS",
    "PYTHONFAULTHANDLER", "MPLBACKEND", "MPLCONFIGDIR", "ROS_LOG_DIR", "ROS_HOME",
})
#: Prefixes of further kept variables: locale, the project's own, ROS console logging, thread
#: counts and caches of the numerical libraries, test and coverage tooling.
INHERITED_PREFIXES = ("LC_", "XDG_", "FLUTTER_", "RCUTILS_", "NUMBA_", "OMP_", "OPENBLAS_", "MKL_",
                      "PYTEST_", "COV_", "COVERAGE_", "TQDM_")
#: Fast DDS's well-known port mapping (RTPS 9.6.1.1): port base, domain gain; a domain's first
#: participant takes metatraffic unicast port PB + DG * domain + d1 (d1 = 10).
_FASTDDS_PORT_BASE, _FASTDDS_DOMAIN_GAIN, _FASTDDS_UNICAST_OFFSET = 7400, 250, 10
#: Participant gain PG (ports per participant id) and how many participant ids are probed.
_FASTDDS_PARTICIPANT_GAIN, _PROBED_PARTICIPANTS = 2, 32
#: The shared, world-writable lock directory of earlier versions (under the temporary
#: directory). Their runs lease only there; so that they do not draw an id we use, a lease in
#: the default lock directory also takes that id's lock there when it can, and passes over ids
#: held there. Never required: someone holding those locks cannot block us.
LEGACY_LOCK_DIRECTORY = "flutter_ros_domains"


@dataclass(frozen=True)
class ProjectPaths:
    """Locations of the project's parts on disk, derived from the project root.

    Attributes
    ----------
    root : str
        The checkout (holds ``src/``, ``ros_ws/``, ``.venv/``).
    venv : str
        The project virtual environment ``<root>/.venv``.
    venv_python : str
        Its interpreter.
    workspace_install : str
        colcon's install space ``<root>/ros_ws/install``.
    flutter_msgs_prefix : str
        Install prefix of the built interface package.
    source_packages : tuple of str
        The ament_python package directories put on ``PYTHONPATH`` (imported from source, so
        edits need no rebuild).
    """

    root: str

    @property
    def venv(self):
        return os.path.join(self.root, ".venv")

    @property
    def venv_python(self):
        return os.path.join(self.venv, "bin", "python")

    @property
    def workspace_install(self):
        return os.path.join(self.root, "ros_ws", "install")

    @property
    def flutter_msgs_prefix(self):
        return os.path.join(self.workspace_install, "flutter_msgs")

    @property
    def dds_profile(self):
        """The project's Fast DDS profile (loopback and shared-memory transports only)."""
        return os.path.join(self.root, "src", "flutter_sim", "flutter_sim", "fastdds_loopback.xml")

    @property
    def source_packages(self):
        return tuple(os.path.join(self.root, "src", name) for name in ("flutter_sim", "flutter_controller"))

    def venv_site_packages(self):
        """Site-packages directories of the venv (one, or none if the venv is missing)."""
        return sorted(glob.glob(os.path.join(self.venv, "lib", "python3*", "site-packages")))

    def flutter_msgs_site_packages(self):
        """Site-packages directories of the built flutter_msgs (none if not built)."""
        return sorted(glob.glob(os.path.join(self.flutter_msgs_prefix, "lib", "python3*", "site-packages")))

    def ros_library_dirs(self):
        """Shared-library directories the ROS wheels and the built workspace need.

        The wheels keep their libraries in ``site-packages/ros_*.libs`` and ``<venv>/lib``
        (what the ``ros_wheels_bootstrapper`` .pth adds before re-executing the interpreter);
        the generated flutter_msgs libraries have no RPATH.
        """
        dirs = [os.path.join(self.flutter_msgs_prefix, "lib"), os.path.join(self.venv, "lib")]
        for site in self.venv_site_packages():
            dirs.extend(sorted(glob.glob(os.path.join(site, "ros_*.libs"))))
        return dirs

    def ament_prefixes(self):
        """Every install prefix colcon built, then the venv (where the ROS wheels install)."""
        built = sorted(
            path for path in glob.glob(os.path.join(self.workspace_install, "*"))
            if os.path.isdir(os.path.join(path, "share"))
        )
        return built + [self.venv]


def project_paths(root=None):
    """The :class:`ProjectPaths` of `root`, ``$FLUTTER_ROOT``, or this source checkout."""
    if root is None:
        root = os.environ.get(ROOT_VARIABLE)
    if root is None:
        # <root>/src/flutter_sim/flutter_sim/ros_runtime.py
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    return ProjectPaths(os.path.abspath(root))


def _prepend(paths, existing):
    parts = list(paths) + [p for p in (existing or "").split(os.pathsep) if p and p not in paths]
    return os.pathsep.join(parts)


def ros_environment(domain_id, base_env=None, root=None):
    """The complete environment for a child process of the project.

    Parameters
    ----------
    domain_id : int
        ROS domain id of the run, in :data:`DOMAIN_IDS`, normally from :func:`isolated_domain`.
    base_env : mapping, optional
        The caller's environment (default ``os.environ``); only its variables in
        :data:`INHERITED_VARIABLES` or starting with one of :data:`INHERITED_PREFIXES` are kept.
        It is not modified.
    root : str, optional
        Project root (default :func:`project_paths`'s).

    Returns
    -------
    dict
        The kept variables plus: ``PYTHONPATH`` (source packages, built flutter_msgs, then the
        caller's), ``LD_LIBRARY_PATH`` (built libraries, ROS wheel libraries, then the
        caller's), ``AMENT_PREFIX_PATH``, ``PATH`` (venv first), ``ROS_DOMAIN_ID``,
        :data:`INHERITED_DOMAIN_VARIABLE`, ``RMW_IMPLEMENTATION``, the DDS transport settings
        ``FASTRTPS_DEFAULT_PROFILES_FILE`` (:attr:`ProjectPaths.dds_profile`),
        ``SKIP_DEFAULT_XML_FILE=1`` (no ``DEFAULT_FASTRTPS_PROFILES.xml`` from the working
        directory) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` (rmw_fastrtps then takes
        the transports from the profile; its LOCALHOST setting would add a UDPv4 transport bound
        to 0.0.0.0). ``_ROS_WHEELS_BOOTSTRAP_COMPLETE=1`` is set because ``LD_LIBRARY_PATH``
        already holds what the wheels' bootstrapper would add, which saves the child its re-exec.
        ``OPENBLAS_NUM_THREADS`` is :data:`BLAS_THREADS` unless the caller set it: the same in
        every process, so a node's linear algebra gives the offline simulation's bits (the
        summation order depends on the thread count; measured: the lock-step bag then differed
        from the offline run by 2.5e-8), and no OpenBLAS threads spin on cores the loop's other
        processes need (measured at load 7 on 2 cores: the controller node's LQG design took
        3.4 s with OpenBLAS's default 2 threads, 0.87 s with 1).
    """
    domain_id = _checked_domain_id(domain_id, "domain_id")
    paths = project_paths(root)
    env = {name: value for name, value in (os.environ if base_env is None else base_env).items()
           if name in INHERITED_VARIABLES or name.startswith(INHERITED_PREFIXES)}
    env["PYTHONPATH"] = _prepend(list(paths.source_packages) + paths.flutter_msgs_site_packages(), env.get("PYTHONPATH"))
    env["LD_LIBRARY_PATH"] = _prepend(paths.ros_library_dirs(), env.get("LD_LIBRARY_PATH"))
    env["AMENT_PREFIX_PATH"] = _prepend(paths.ament_prefixes(), env.get("AMENT_PREFIX_PATH"))
    env["PATH"] = _prepend([os.path.join(paths.venv, "bin")], env.get("PATH"))
    env["_ROS_WHEELS_BOOTSTRAP_COMPLETE"] = "1"
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env[INHERITED_DOMAIN_VARIABLE] = str(domain_id)
    env["RMW_IMPLEMENTATION"] = RMW_IMPLEMENTATION
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = paths.dds_profile
    env["SKIP_DEFAULT_XML_FILE"] = "1"
    env.setdefault("OPENBLAS_NUM_THREADS", str(BLAS_THREADS))
    return env


def _checked_domain_id(value, what):
    try:
        domain_id = int(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be an integer ROS domain id, got {value!r}") from None
    if domain_id not in DOMAIN_IDS:
        raise InputError(f"{what} must be in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1}, got {domain_id}")
    return domain_id


def lock_directory():
    """Directory of this user's domain lock files, created private (0700) if missing.

    ``$FLUTTER_DOMAIN_LOCK_DIR``, else ``<tmp>/flutter_ros_domains-<uid>``.

    Raises
    ------
    InputError
        The path exists but is not a directory owned by this user and closed to group and
        others (a directory another user made or can write could hold our leases).
    """
    path = os.environ.get(LOCK_DIR_VARIABLE) or os.path.join(tempfile.gettempdir(),
                                                             f"flutter_ros_domains-{os.getuid()}")
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    except OSError as exc:
        raise InputError(f"cannot create the domain lock directory {path} ({exc.strerror}); set "
                         f"{LOCK_DIR_VARIABLE} to a private directory") from None
    info = os.lstat(path)
    problem = None
    if not stat.S_ISDIR(info.st_mode):
        problem = "is not a directory"
    elif info.st_uid != os.getuid():
        problem = f"belongs to uid {info.st_uid}, not to this user (uid {os.getuid()})"
    elif info.st_mode & 0o077:
        problem = f"is open to other users (mode {stat.S_IMODE(info.st_mode):04o}, must be 0700)"
    if problem:
        raise InputError(f"domain lock directory {path} {problem}; remove it or set {LOCK_DIR_VARIABLE} "
                         f"to a private directory")
    return path


def _domain_in_use(domain_id):
    """Whether a DDS participant (anyone's) holds one of the domain's first participant ports
    (metatraffic unicast of participant ids 0..31) on 127.0.0.1.

    Other users lease from their own lock directories; this is how their runs are seen.
    """
    first = _FASTDDS_PORT_BASE + _FASTDDS_DOMAIN_GAIN * domain_id + _FASTDDS_UNICAST_OFFSET
    for participant in range(_PROBED_PARTICIPANTS):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind(("127.0.0.1", first + _FASTDDS_PARTICIPANT_GAIN * participant))
        except OSError:
            return True
        finally:
            probe.close()
    return False


_LEGACY_BUSY = object()


def _legacy_lock(domain_id):
    """Take the id's lock in :data:`LEGACY_LOCK_DIRECTORY` too, if that directory exists.

    Returns the lock's fd, None when there is nothing to take (no such directory, or it cannot
    be used), or ``_LEGACY_BUSY`` when another process holds it. The file is opened without
    following symlinks (the directory is world-writable).
    """
    path = os.path.join(tempfile.gettempdir(), LEGACY_LOCK_DIRECTORY, f"domain-{domain_id}.lock")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return _LEGACY_BUSY
    return fd


class DomainLease:
    """An exclusive hold on one ROS domain id for the lifetime of a run.

    Attributes
    ----------
    domain_id : int
        The leased id.
    inherited : bool
        True if the id came from the parent (``FLUTTER_ROS_DOMAIN_ID``); the parent holds the
        lock then, and :meth:`release` does nothing.
    """

    def __init__(self, domain_id, lock_fd=None, legacy_fd=None):
        self.domain_id = domain_id
        self._fds = [fd for fd in (lock_fd, legacy_fd) if fd is not None]
        self.inherited = lock_fd is None

    def keep_across_exec(self):
        """Let the locks survive ``os.exec*`` of this process (flock belongs to the open file)."""
        for fd in self._fds:
            os.set_inheritable(fd, True)

    def release(self):
        """Give the domain id back (closing the lock files drops the flocks)."""
        while self._fds:
            os.close(self._fds.pop())

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.release()


def lease_domain(environ=None, fresh=False):
    """Lease a ROS domain id that no other running project process uses.

    Parameters
    ----------
    environ : mapping, optional
        Where to look for an inherited domain (default ``os.environ``).
    fresh : bool, optional
        Lease a new id even inside a run that has one (a test that needs its own domain).

    Returns
    -------
    DomainLease
        The parent's domain if :data:`INHERITED_DOMAIN_VARIABLE` is set, else an id of
        :data:`DOMAIN_IDS` no lease of this user holds (tried from a random start, to spread
        concurrent runs), preferring one on which no DDS participant lives yet and (default
        lock directory only) that no run of an earlier version holds in
        :data:`LEGACY_LOCK_DIRECTORY`.

    Raises
    ------
    InputError
        If the inherited id is invalid, or every id is leased.
    """
    environ = os.environ if environ is None else environ
    inherited = environ.get(INHERITED_DOMAIN_VARIABLE)
    if inherited and not fresh:
        return DomainLease(_checked_domain_id(inherited, INHERITED_DOMAIN_VARIABLE))
    directory = lock_directory()
    with_legacy = not os.environ.get(LOCK_DIR_VARIABLE)
    ids = list(DOMAIN_IDS)
    start = random.randrange(len(ids))
    busy = []  # leased here, but someone else's run is on that domain already
    for domain_id in ids[start:] + ids[:start]:
        fd = os.open(os.path.join(directory, f"domain-{domain_id}.lock"), os.O_RDONLY | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                continue
            raise
        legacy = _legacy_lock(domain_id) if with_legacy else None
        if legacy is not _LEGACY_BUSY and not _domain_in_use(domain_id):
            for _, other_fd in busy:
                os.close(other_fd)
            return DomainLease(domain_id, fd, legacy)
        if legacy not in (None, _LEGACY_BUSY):
            os.close(legacy)
        busy.append((domain_id, fd))
    if busy:  # every free id is someone else's too: share one rather than fail
        for _, other_fd in busy[1:]:
            os.close(other_fd)
        return DomainLease(*busy[0])
    raise InputError(f"all ROS domain ids {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} are leased by running "
                     f"project processes (lock files in {directory})")


@contextlib.contextmanager
def isolated_domain(fresh=False):
    """Context manager: lease a domain id (see :func:`lease_domain`), yield it, release it.

    Examples
    --------
    >>> with isolated_domain() as domain_id:                      # doctest: +SKIP
    ...     subprocess.run(cmd, env=ros_environment(domain_id))
    """
    with lease_domain(fresh=fresh) as lease:
        yield lease.domain_id


def _exec_in_project_environment(command):
    """``python -m flutter_sim.ros_runtime COMMAND...``: exec COMMAND on a leased domain.

    The lease's lock file stays open across the exec, so the command holds the domain for its
    whole life; this is how ``scripts/flutter`` starts the CLI.
    """
    if not command:
        print("usage: python -m flutter_sim.ros_runtime COMMAND [ARG...]", file=sys.stderr)
        return 2
    try:
        lease = lease_domain()
        env = ros_environment(lease.domain_id)
    except InputError as exc:
        print(f"flutter: error: {exc}", file=sys.stderr)
        return 2
    lease.keep_across_exec()
    os.execvpe(command[0], command, env)


if __name__ == "__main__":
    sys.exit(_exec_in_project_environment(sys.argv[1:]))
