import pytest
import torch


@pytest.fixture(autouse=True)
def _single_thread_and_seed():
    """The test machine is shared: one thread, and a fixed seed for reproducible random inits and crops."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(threads)
