"""Which URLs the service may post webhooks to: the ``webhook_allow`` setting, against SSRF.

A callback URL is a request the service makes on a tenant's behalf, from inside the
network, so a URL is only accepted when the allow-list says so, and is checked again at
every send (settings and DNS change). An entry of ``webhook_allow`` is one of

- a network in CIDR notation (``127.0.0.0/8``, ``::1/128``, ``10.20.0.0/16``): any host
  whose addresses all lie in allowed networks may be called;
- a host name (``hooks.example.com``) or a pattern of them (``*.example.com``: its
  sub-domains), or a URL prefix (``https://plm.example.com/hooks/``): that host (that URL
  prefix) may be called when every address it resolves to is public (``is_global``).

So a name entry never opens a private, loopback or link-local address: only a network
entry does. The default, ``127.0.0.0/8, ::1/128, localhost``, allows this machine only.

The host is resolved here and the send connects to one of the very addresses checked (the
``Host`` header and TLS name stay the URL's), so a name that re-resolves elsewhere between
the check and the connect (DNS rebinding) does not move the request.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass
from urllib.parse import urlsplit

__all__ = ["AllowList", "Target", "TargetRefused"]

IPAddress = ipaddress.IPv4Address | ipaddress.IPv6Address


class TargetRefused(ValueError):
    """A callback URL that the allow-list (or URL syntax) refuses.

    Attributes
    ----------
    rule : str
        Which rule refused it: ``scheme``, ``credentials``, ``host``, ``resolve`` or
        ``webhook_allow``.
    """

    def __init__(self, rule: str, message: str):
        super().__init__(message)
        self.rule = rule


@dataclass(frozen=True)
class Target:
    """A checked callback URL: where to connect and what to ask for."""

    url: str
    scheme: str
    host: str  # as in the URL (Host header, TLS server name), brackets stripped
    port: int
    path: str  # path and query, at least "/"
    addresses: tuple[str, ...]  # the checked addresses, in resolver order


def _address(text: str) -> IPAddress | None:
    try:
        ip = ipaddress.ip_address(text.split("%", 1)[0])
    except ValueError:
        return None
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        return ip.ipv4_mapped  # ::ffff:10.0.0.1 is 10.0.0.1
    return ip


def _resolve(host: str, port: int) -> list[str]:
    infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    return list(dict.fromkeys(info[4][0] for info in infos))


@dataclass(frozen=True)
class AllowList:
    """The parsed ``webhook_allow`` setting (see the module docstring)."""

    networks: tuple[ipaddress.IPv4Network | ipaddress.IPv6Network, ...]
    hosts: tuple[str, ...]  # lower case; "*.example.com" patterns included
    prefixes: tuple[str, ...]
    entries: tuple[str, ...]

    @classmethod
    def parse(cls, entries) -> AllowList:
        """Parse the setting's entries; raises ``ValueError`` naming a bad one."""
        networks, hosts, prefixes = [], [], []
        for raw in entries:
            entry = raw.strip()
            if not entry:
                continue
            if "://" in entry:
                parts = urlsplit(entry)
                if parts.scheme not in ("http", "https") or not parts.hostname:
                    raise ValueError(f"webhook_allow entry {entry!r}: a URL prefix must be "
                                     f"http(s)://host[:port][/path]")
                prefixes.append(entry)
                continue
            try:
                networks.append(ipaddress.ip_network(entry, strict=False))
                continue
            except ValueError:
                pass
            name = entry.lower().rstrip(".")
            label = name[2:] if name.startswith("*.") else name
            if not label or any(c in label for c in "/:*@ "):
                raise ValueError(f"webhook_allow entry {entry!r} is neither a network "
                                 f"(10.0.0.0/8), a host (hooks.example.com, *.example.com) "
                                 f"nor a URL prefix (https://host/path)")
            hosts.append(name)
        return cls(tuple(networks), tuple(hosts), tuple(prefixes),
                   tuple(e.strip() for e in entries if e.strip()))

    def _named(self, url: str, host: str) -> bool:
        for pattern in self.hosts:
            if pattern.startswith("*."):
                if host.endswith(pattern[1:]):
                    return True
            elif host == pattern:
                return True
        return any(url.startswith(prefix) for prefix in self.prefixes)

    def _in_networks(self, ip: IPAddress) -> bool:
        return any(ip.version == net.version and ip in net for net in self.networks)

    def check(self, url: str, resolve=_resolve) -> Target:
        """The target of ``url`` when allowed.

        Parameters
        ----------
        url : str
        resolve : callable, optional
            ``resolve(host, port) -> list of address strings`` (default: the system's
            resolver); a literal address is not resolved.

        Raises
        ------
        TargetRefused
            Naming the rule and the offending value.
        """
        try:
            parts = urlsplit(url)
            port = parts.port
        except ValueError as exc:
            raise TargetRefused("host", f"{url!r} is not a valid URL: {exc}") from None
        scheme = parts.scheme.lower()
        if scheme not in ("http", "https"):
            raise TargetRefused("scheme", f"the scheme must be http or https, not "
                                          f"{parts.scheme or 'none'!r}")
        if parts.username is not None or parts.password is not None:
            raise TargetRefused("credentials", "a callback_url must not carry credentials "
                                               "(user:password@); webhooks are signed instead")
        host = (parts.hostname or "").rstrip(".")
        if not host:
            raise TargetRefused("host", f"{url!r} has no host")
        port = port or (443 if scheme == "https" else 80)
        literal = _address(host)
        if literal is not None:
            addresses = [str(literal)]
        else:
            try:
                addresses = resolve(host, port)
            except (OSError, UnicodeError) as exc:
                raise TargetRefused("resolve", f"host {host!r} does not resolve: "
                                               f"{exc}") from None
            if not addresses:
                raise TargetRefused("resolve", f"host {host!r} resolves to no address")
        named = self._named(url, host.lower())
        for text in addresses:
            ip = _address(text)
            if ip is None:
                raise TargetRefused("resolve", f"host {host!r} resolved to {text!r}, not an "
                                               f"address")
            if self._in_networks(ip) or (named and ip.is_global):
                continue
            why = ("a name entry allows public addresses only" if named
                   else "neither the host nor its address is listed")
            raise TargetRefused(
                "webhook_allow",
                f"host {host!r} (address {ip}) is not allowed by the webhook_allow setting "
                f"({', '.join(self.entries) or 'empty'}): {why}")
        path = parts.path or "/"
        if parts.query:
            path += "?" + parts.query
        return Target(url, scheme, host, port, path, tuple(addresses))
