"""Clients of the served models: a robot's runtime reaching `pepper-app serve` over zenoh.

`RemotePolicy` and the remote text model implement the same `Policy` and
estimator interfaces as the in-process models, so trees and leaves do not change.
"""
