import pytest


def pytest_addoption(parser):
    parser.addoption("--qp-count", type=int, default=10000, help="number of random QPs in test_qp_reference")
    parser.addoption("--seed", type=int, default=20261214, help="seed of the randomized tests")


@pytest.fixture
def qp_count(request):
    return request.config.getoption("--qp-count")


@pytest.fixture
def seed(request):
    return request.config.getoption("--seed")
