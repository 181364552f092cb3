"""The GPU options on a machine without a GPU: ``n_gpu_layers`` (llama, ``--gpu-layers``) and
``device`` (transformers, ``--device``) reach the backends, bad values are one-line errors, and
a CPU build of llama-cpp-python takes ``n_gpu_layers`` and answers as without it."""

from __future__ import annotations

import importlib.util
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from offline_llmrl.backends import BackendError, backend_from_name
from offline_llmrl.backends.llama import LlamaBackend
from offline_llmrl.backends.transformers_hf import DEVICES, TransformersBackend, pick_device
from offline_llmrl.cli.options import CliError, backend_options

HAS_LLAMA = importlib.util.find_spec("llama_cpp") is not None

pytestmark = pytest.mark.slow  # loads the bundled model or trains: the slow tier


def cli(capsys, *args: str) -> tuple[int, str, str]:
    """``offline-llmrl ARGS`` in this process: its exit code, stdout and stderr."""
    from offline_llmrl.cli import main

    argv = sys.argv
    sys.argv = ["offline-llmrl", *args]
    try:
        main()
        code = 0
    except SystemExit as e:
        code = int(e.code or 0)
    finally:
        sys.argv = argv
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("value", [-2, 1.5, "all", True, None])
def test_n_gpu_layers_is_a_number_of_layers_or_minus_one(value):
    with pytest.raises(BackendError, match=r"n_gpu_layers .*-1"):
        LlamaBackend(n_gpu_layers=value)


def test_backend_from_name_refuses_n_gpu_layers_below_minus_one_and_where_it_means_nothing():
    with pytest.raises(BackendError, match=r"n_gpu_layers must be a number at least -1"):
        backend_from_name("llama", n_gpu_layers=-3)
    with pytest.raises(BackendError, match=r"the rules backend takes no option 'n_gpu_layers'"):
        backend_from_name("rules", n_gpu_layers=1)
    with pytest.raises(BackendError, match=r"the llama backend takes no option 'device'"):
        backend_from_name("llama", device="cuda")


def test_the_cli_options_reach_the_backend_options():
    assert backend_options(gpu_layers=-1, device="auto") == {"n_gpu_layers": -1, "device": "auto"}
    assert backend_options(gpu_layers=0) == {"n_gpu_layers": 0}
    assert backend_options() == {}
    with pytest.raises(CliError, match=r"--gpu-layers .* -1 for all; got -2"):
        backend_options(gpu_layers=-2)
    with pytest.raises(CliError, match=r"unknown --device 'gpu'; choose one of cpu, cuda, auto"):
        backend_options(device="gpu")


@pytest.mark.parametrize("command", ["ask", "train", "probe", "judge"])
def test_the_commands_that_build_a_model_backend_take_the_gpu_flags(command, capsys):
    code, out, _ = cli(capsys, command, "--help")
    assert code == 0 and "--gpu-layers" in out and "--device" in out


@pytest.mark.parametrize(("args", "words"), [
    (["--backend", "llama", "--gpu-layers", "-2"], "--gpu-layers is a number of layers"),
    (["--backend", "rules", "--gpu-layers", "4"], "takes no option 'n_gpu_layers'"),
    (["--backend", "transformers", "--device", "tpu"], "unknown --device 'tpu'"),
])
def test_bad_gpu_flags_are_one_line_errors(args, words, capsys):
    code, _, err = cli(capsys, "ask", "--no-cache", *args)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and words in lines[0], err


@pytest.mark.parametrize("device", ["gpu", "CUDA", "", "cuda:0"])
def test_an_unknown_device_names_the_allowed_ones(device):
    with pytest.raises(BackendError, match=r"unknown device .*; choose one of cpu, cuda, auto$"):
        TransformersBackend(device=device)


def _torch(cuda: bool, built: str | None = "12.4"):
    return SimpleNamespace(cuda=SimpleNamespace(is_available=lambda: cuda), __version__="2.x",
                           version=SimpleNamespace(cuda=built))


def test_auto_picks_cuda_only_where_torch_sees_a_gpu():
    assert DEVICES == ("cpu", "cuda", "auto")
    assert pick_device(_torch(True), "auto") == "cuda"
    assert pick_device(_torch(False), "auto") == "cpu"
    assert pick_device(_torch(True), "cpu") == "cpu"
    assert pick_device(_torch(True), "cuda") == "cuda"
    with pytest.raises(BackendError, match=r"built without CUDA; use device cpu or auto"):
        pick_device(_torch(False, None), "cuda")
    with pytest.raises(BackendError, match=r"built for CUDA 12.4 but sees no GPU"):
        pick_device(_torch(False), "cuda")


def test_cuda_without_a_gpu_is_a_one_line_error():
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA GPU")
    with pytest.raises(BackendError, match=r"device 'cuda' asked for, but torch .*") as e:
        backend_from_name("transformers", device="cuda")
    assert "\n" not in str(e.value)


def _next_logits(backend: LlamaBackend, prompt: str) -> np.ndarray:
    """The logits after ``prompt``; what the KV cache holds of it from the decision just made is
    kept (bit for bit a fresh evaluation's: tests/test_llama_backend.py)."""
    from offline_llmrl.finetune.check import last_logits_llama

    return last_logits_llama(backend, prompt).copy()


@pytest.mark.llama
@pytest.mark.skipif(not HAS_LLAMA, reason="the llama extra is not installed")
def test_a_cpu_build_takes_n_gpu_layers_and_answers_as_without_it():
    from llama_cpp import llama_supports_gpu_offload

    from offline_llmrl.models import default_model_path
    from offline_llmrl.probe import sample_states
    from offline_llmrl.prompts import PromptTemplate

    if llama_supports_gpu_offload():
        pytest.skip("this llama-cpp-python build offloads to a GPU")
    if not default_model_path().exists():
        pytest.skip("bundled model missing (offline-llmrl models fetch)")
    cpu = LlamaBackend(n_threads=1, adapter="none")
    with pytest.warns(UserWarning, match="no GPU offload, every layer runs on the CPU"):
        asked = backend_from_name("llama", n_threads=1, adapter="none", n_gpu_layers=-1)
    assert asked.n_gpu_layers == -1 and not asked.gpu_offload and not cpu.gpu_offload
    assert asked.model_id == cpu.model_id  # one decision cache for both
    # llama.cpp was asked for every layer (-1 is its "all"), and runs them on the CPU
    assert asked.llm.model_params.n_gpu_layers == 0x7FFFFFFF
    assert cpu.llm.model_params.n_gpu_layers == 0
    template = PromptTemplate.load("compact")
    for scene in sample_states(3, seed=4):
        req = template.render(scene, "IDLE")
        assert asked.decide(req).raw == cpu.decide(req).raw
        prompt = cpu.format_chat(req.messages)
        assert np.array_equal(_next_logits(asked, prompt), _next_logits(cpu, prompt))
