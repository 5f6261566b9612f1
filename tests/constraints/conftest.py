"""Shared fixtures for the constraint tests."""

import pytest

from tests.helpers import fd_jacobian


@pytest.fixture
def fd():
    return fd_jacobian
