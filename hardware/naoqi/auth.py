"""The client authenticator NAOqi 2.9 asks for on `tcps://IP:9503`.

libqi calls `newAuthenticator()` on the factory for every connection and sends
`initialAuthData()` during the handshake; NAOqi 2.9 accepts `{'user', 'token'}`.
"""

from __future__ import annotations


class UserTokenAuthenticator:
    """Answers the handshake with `{'user', 'token'}`; it expects no further challenge."""

    def __init__(self, user: str, token: str) -> None:
        self._user = user
        self._token = token

    def initialAuthData(self) -> dict[str, str]:
        return {"user": self._user, "token": self._token}

    def _processAuth(self, data: object) -> dict[str, str]:
        return {}


class UserTokenAuthenticatorFactory:
    """Hands libqi a fresh authenticator per connection; counts them for diagnostics."""

    def __init__(self, user: str, token: str) -> None:
        self._user = user
        self._token = token
        self.created = 0

    def newAuthenticator(self) -> UserTokenAuthenticator:
        self.created += 1
        return UserTokenAuthenticator(self._user, self._token)
