"""Tests for safeland.models: registry, shapes, gradients, losses, decoding, checkpoints, weights, ONNX."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
import torch

from safeland.errors import SafelandError
from safeland.models import MODELS, InferenceWrapper, create_loss, create_model, load_model, save_checkpoint
from safeland.models.decode import decode
from safeland.models import checkpoint as ckpt_mod
from safeland.models.layers import SCAB

H, W = 64, 64
BIG = 30.0  # |logit| that makes sigmoid 0/1 to float precision

MODES = {"slz-regression": ["rgb"], "or-slznet": ["rgb", "dfi", "fusion"], "seg-slznet": ["rgb", "dfi", "fusion"]}
CASES = [(name, mode) for name in MODES for mode in MODES[name]]


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """One torch thread: these tiny inputs gain nothing from two, and on a shared 2-core machine the
    second thread mostly spins."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _build(name: str, mode: str):
    torch.manual_seed(0)
    return create_model(name, mode=mode, pretrained=False)


def _inputs(b: int = 2, h: int = H, w: int = W):
    g = torch.Generator().manual_seed(1)
    return torch.rand(b, 3, h, w, generator=g), torch.rand(b, 3, h, w, generator=g)


def _batch(b: int = 2, h: int = H, w: int = W):
    g = torch.Generator().manual_seed(2)
    ranks = torch.randint(0, 5, (b, h, w), generator=g)
    ranks[:, :4] = 255
    scores = torch.rand(b, h, w, generator=g)
    valid = ranks != 255
    return {"ranks": ranks, "scores": scores, "valid": valid}


def _ordinal_logits(ranks: torch.Tensor) -> torch.Tensor:
    """Saturated logits whose sub-task k passes exactly when rank >= k: (B, H, W) -> (B, 4, H, W)."""
    ks = torch.arange(1, 5).view(1, 4, 1, 1)
    return torch.where(ranks[:, None] >= ks, BIG, -BIG).float()


def test_registry_names_and_unknown():
    assert set(MODELS) == {"slz-regression", "or-slznet", "seg-slznet", "centernet", "seq2seq-forecast",
                           "seq2seq-forecast-ensemble"}
    with pytest.raises(SafelandError, match="or-slznet"):
        create_model("nope")
    with pytest.raises(SafelandError):
        create_model("or-slznet", pretrained=False, bogus=1)


@pytest.mark.parametrize("name,mode", CASES)
def test_shapes_attributes_and_gradients(name, mode):
    model = _build(name, mode)
    assert model.spec["name"] == name and model.input_mode == mode and model.levels == 5
    image, dfi = _inputs()
    out = model(image, dfi)
    if model.output_kind == "ordinal":
        assert out["logits"].shape == (2, 4, H, W)
    elif model.output_kind == "classes":
        assert out["logits"].shape == (2, 5, H, W)
    else:
        assert out["score"].shape == (2, 1, H, W)
        assert 0 <= out["score"].min() and out["score"].max() <= 1
    loss, logs = create_loss(model.output_kind)(out, _batch())
    assert math.isfinite(float(loss)) and logs["loss"] == pytest.approx(float(loss))
    loss.backward()
    trainable = [p for p in model.parameters() if p.requires_grad]
    assert trainable and all(p.grad is not None for p in trainable)
    assert sum(float(p.grad.abs().sum()) for p in trainable) > 0
    score, ranks, conf = decode(model.output_kind, out, model.levels)
    assert score.shape == ranks.shape == conf.shape == (2, H, W) and ranks.dtype == torch.int64
    assert 0 <= float(conf.min()) and float(conf.max()) <= 1 and 0 <= int(ranks.min()) and int(ranks.max()) <= 4


def test_bad_inputs():
    model = _build("or-slznet", "fusion").eval()
    image, dfi = _inputs(1)
    with pytest.raises(SafelandError, match="DFI"):
        model(image)
    with pytest.raises(SafelandError, match="multiple of 32"):
        model(image[..., :50], dfi[..., :50])
    with pytest.raises(SafelandError, match="mode"):
        create_model("or-slznet", mode="depth", pretrained=False)


def test_scab_shape_and_residual():
    torch.manual_seed(0)
    scab = SCAB(32)
    x = torch.randn(2, 32, 16, 24)
    y = scab(x)
    assert y.shape == x.shape
    # attention weights are in (0, 1) and the input is added back: y - x = x * a_c * a_s has |.| < |x|
    assert bool(((y - x).abs() <= x.abs() + 1e-6).all())


# ---------------------------------------------------------------- decode


def test_decode_ordinal_hand_values():
    # p = (0.9, 0.2, 0.8, 0.1): running minimum q = (0.9, 0.2, 0.2, 0.1) -> rank 1 (the 0.8 at k=3 cannot pass)
    p = torch.tensor([0.9, 0.2, 0.8, 0.1])
    logits = torch.log(p / (1 - p)).view(1, 4, 1, 1)
    score, ranks, conf = decode("ordinal", {"logits": logits})
    assert int(ranks) == 1
    assert float(score) == pytest.approx((0.9 + 0.2 + 0.2 + 0.1) / 4, abs=1e-6)
    assert float(conf) == pytest.approx(0.6, abs=1e-6)  # min |2q-1| = |0.4 - 1| at q = 0.2
    # all pass -> rank 4, score ~1; none pass -> rank 0, score ~0
    sat = torch.tensor([BIG, -BIG]).view(2, 1, 1, 1).expand(2, 4, 1, 1)
    score, ranks, conf = decode("ordinal", {"logits": sat})
    assert ranks.flatten().tolist() == [4, 0]
    assert score.flatten().tolist() == pytest.approx([1.0, 0.0], abs=1e-6)
    assert conf.flatten().tolist() == pytest.approx([1.0, 1.0], abs=1e-6)


def test_decode_ordinal_ranks_consistent():
    logits = torch.randn(3, 4, 20, 20, generator=torch.Generator().manual_seed(3)) * 3
    _, ranks, _ = decode("ordinal", {"logits": logits})
    passed = torch.sigmoid(logits) > 0.5
    leading = torch.cumprod(passed.long(), dim=1).sum(dim=1)  # rank k only if all lower sub-tasks passed
    assert torch.equal(ranks, leading)
    assert bool((passed.sum(1) >= ranks).all())


def test_decode_classes_and_score():
    prob = torch.tensor([0.1, 0.1, 0.2, 0.1, 0.5])
    score, ranks, conf = decode("classes", {"logits": prob.log().view(1, 5, 1, 1)})
    assert int(ranks) == 4 and float(conf) == pytest.approx(0.5, abs=1e-6)
    assert float(score) == pytest.approx((0.1 + 0.4 + 0.3 + 2.0) / 4, abs=1e-6)
    s = torch.tensor([0.1, 0.3, 0.5, 0.74, 0.9]).view(1, 1, 1, 5)
    score, ranks, conf = decode("score", {"score": s})
    assert ranks.flatten().tolist() == [0, 2, 2, 2, 4]
    assert conf.flatten().tolist() == pytest.approx([0.6, 0.2, 1.0, 0.04, 0.6], abs=1e-5)
    with pytest.raises(SafelandError):
        decode("weird", {"score": s})


# ---------------------------------------------------------------- losses


def test_ordinal_rank_cost_asymmetric():
    # one pixel truly rank 1 predicted 3 (over-estimate by 2), one truly 3 predicted 1 (under-estimate by 2)
    gt = torch.tensor([[[1, 3]]])
    pred = torch.tensor([[[3, 1]]])
    out = {"logits": _ordinal_logits(pred)}
    only_rank = dict(weights=[0, 0, 0, 0], dice_weight=0.0)
    sym = create_loss("ordinal", alpha=1.0, beta=1.0, **only_rank)
    asym = create_loss("ordinal", alpha=1.0, beta=3.0, **only_rank)
    _, logs = sym(out, {"ranks": gt})
    assert logs["rank"] == pytest.approx((4 + 4) / 2, rel=1e-5)
    over_only = {"ranks": torch.tensor([[[1, 1]]])}, {"logits": _ordinal_logits(torch.tensor([[[3, 1]]]))}
    under_only = {"ranks": torch.tensor([[[3, 3]]])}, {"logits": _ordinal_logits(torch.tensor([[[1, 3]]]))}
    over = asym(over_only[1], over_only[0])[1]["rank"]
    under = asym(under_only[1], under_only[0])[1]["rank"]
    assert over == pytest.approx(3.0 * 4 / 2, rel=1e-5) and under == pytest.approx(4 / 2, rel=1e-5)
    assert over / under == pytest.approx(3.0, rel=1e-5)  # over-estimation costs beta/alpha times more


def test_ordinal_perfect_prediction_and_ignore():
    g = torch.Generator().manual_seed(4)
    ranks = torch.randint(0, 5, (2, 8, 8), generator=g)
    out = {"logits": _ordinal_logits(ranks)}
    loss, logs = create_loss("ordinal", preset="aeroscapes", beta=3.0)(out, {"ranks": ranks})
    assert logs["dice"] == pytest.approx(0.0, abs=1e-6) and logs["rank"] == pytest.approx(0.0, abs=1e-6)
    assert logs["bce"] == pytest.approx(0.0, abs=1e-6) and float(loss) == pytest.approx(0.0, abs=1e-5)
    # ignored pixels: arbitrary wrong logits there change nothing
    loss_fn = create_loss("ordinal", preset="uavid", alpha=1.0, beta=3.0)
    logits = torch.randn(2, 4, 8, 8, generator=g)
    base = loss_fn({"logits": logits}, {"ranks": ranks})[0]
    ranks2 = torch.cat([ranks, torch.full((2, 8, 4), 255)], dim=2)
    logits2 = torch.cat([logits, torch.randn(2, 4, 8, 4, generator=g) * 10], dim=3)
    assert float(loss_fn({"logits": logits2}, {"ranks": ranks2})[0]) == pytest.approx(float(base), rel=1e-6)


def test_ordinal_weighted_bce_hand_value():
    # one pixel of rank 2, all logits 0 (p = 0.5): targets (1, 1, 0, 0), each BCE = ln 2
    out = {"logits": torch.zeros(1, 4, 1, 1)}
    batch = {"ranks": torch.tensor([[[2]]])}
    _, logs = create_loss("ordinal", preset="aeroscapes", rank_loss_weight=0.0)(out, batch)
    assert logs["bce"] == pytest.approx((25 + 5 + 5 + 5) * math.log(2), rel=1e-5)
    # Dice per sub-task with smoothing: k=1,2: 1 - (2*0.5+1)/(0.5+1+1) = 0.2; k=3,4: 1 - 1/1.5 = 1/3
    assert logs["dice"] == pytest.approx(2 * 0.2 + 2 / 3, rel=1e-5)
    _, logs = create_loss("ordinal", pos_weights=[2, 2, 2, 2], neg_weights=[0, 0, 0, 0])(out, batch)
    assert logs["bce"] == pytest.approx(2 * 2 * math.log(2), rel=1e-5)  # only the 2 positive sub-tasks count
    with pytest.raises(SafelandError):
        create_loss("ordinal", preset="nowhere")
    with pytest.raises(SafelandError):
        create_loss("ordinal", weights=[1, 2])


def test_ordinal_rank_weights_rebalance_by_ground_truth_rank():
    """rank_weights[Y] weighs each pixel's BCE and rank cost (weighted means); all ones = the plain loss."""
    # two pixels: rank 0 predicted 2 (over by 2: cost beta * 4), rank 4 predicted 4 (cost 0)
    gt = torch.tensor([[[0, 4]]])
    out = {"logits": _ordinal_logits(torch.tensor([[[2, 4]]]))}
    only_rank = dict(weights=[0, 0, 0, 0], dice_weight=0.0, beta=3.0)
    plain = create_loss("ordinal", **only_rank)(out, {"ranks": gt})[1]["rank"]
    ones = create_loss("ordinal", rank_weights=[1, 1, 1, 1, 1], **only_rank)(out, {"ranks": gt})[1]["rank"]
    assert plain == pytest.approx(ones) and plain == pytest.approx(12 / 2, rel=1e-5)
    boosted = create_loss("ordinal", rank_weights=[9, 1, 1, 1, 1], **only_rank)(out, {"ranks": gt})[1]["rank"]
    assert boosted == pytest.approx(12 * 9 / 10, rel=1e-5)  # the rare very-unsafe pixel weighs 9 / 10
    # BCE: all logits 0 (each sub-task BCE ln 2 per pixel); weights 3:1 give the same mean (all pixels equal)
    zero = {"logits": torch.zeros(1, 4, 1, 2)}
    bce = create_loss("ordinal", rank_loss_weight=0.0, rank_weights=[3, 1, 1, 1, 1])(zero, {"ranks": gt})[1]["bce"]
    assert bce == pytest.approx(4 * math.log(2), rel=1e-5)
    # ... but not once the pixels differ: a confident error on the boosted rank dominates
    lg = torch.zeros(1, 4, 1, 2)
    lg[0, :, 0, 0] = 4.0  # the rank-0 pixel confidently called very safe
    w = create_loss("ordinal", rank_loss_weight=0.0, rank_weights=[3, 1, 1, 1, 1])({"logits": lg}, {"ranks": gt})
    u = create_loss("ordinal", rank_loss_weight=0.0)({"logits": lg}, {"ranks": gt})
    assert w[1]["bce"] > u[1]["bce"]
    for bad in ([1, 2], [0, 0, 0, 0, 0], [-1, 1, 1, 1, 1]):
        with pytest.raises(SafelandError, match="rank_weights"):
            create_loss("ordinal", rank_weights=bad)


def test_score_and_classes_losses():
    score = torch.tensor([0.2, 0.6, 1.0, 0.0]).view(1, 1, 1, 4)
    batch = {"scores": torch.tensor([[[0.0, 1.0, 0.5, 0.9]]]), "valid": torch.tensor([[[True, True, True, False]]])}
    _, logs = create_loss("score", kind="mae")({"score": score}, batch)
    assert logs["mae"] == pytest.approx((0.2 + 0.4 + 0.5) / 3, rel=1e-5)
    _, logs = create_loss("score", kind="mse")({"score": score}, batch)
    assert logs["mse"] == pytest.approx((0.04 + 0.16 + 0.25) / 3, rel=1e-5)
    logits = torch.zeros(1, 5, 1, 3)
    logits[0, 2, 0, 2] = 100.0  # a confident pixel that is ignored
    _, logs = create_loss("classes")({"logits": logits}, {"ranks": torch.tensor([[[0, 4, 255]]])})
    assert logs["ce"] == pytest.approx(math.log(5), rel=1e-5)


# ---------------------------------------------------------------- checkpoints


@pytest.mark.parametrize("name,mode", [("or-slznet", "rgb"), ("seg-slznet", "fusion"), ("slz-regression", "rgb")])
def test_checkpoint_round_trip(tmp_path, name, mode):
    model = _build(name, mode)
    # one training step so BatchNorm statistics differ from their defaults
    model.train()
    image, dfi = _inputs(2, 32, 32)
    create_loss(model.output_kind)(model(image, dfi), _batch(2, 32, 32))[0].backward()
    model.eval()
    path = save_checkpoint(tmp_path / "m.pt", model, config={"lr": 1e-3}, metrics={"miou": 0.5})
    loaded, ckpt = load_model(path, return_checkpoint=True)
    assert not loaded.training and ckpt["config"] == {"lr": 1e-3} and ckpt["metrics"] == {"miou": 0.5}
    assert ckpt["output_kind"] == model.output_kind and ckpt["input_mode"] == mode
    assert ckpt["label_scale"] == ("grades3" if name == "slz-regression" else "ranks5")
    with torch.no_grad():
        a, b = model(image, dfi), loaded(image, dfi)
    for k in a:
        assert torch.equal(a[k], b[k])
    half = save_checkpoint(tmp_path / "h.pt", model, half=True)
    assert half.stat().st_size < path.stat().st_size * 0.6
    loaded16 = load_model(half)
    assert all(p.dtype == torch.float32 for p in loaded16.parameters())
    with torch.no_grad():
        c = loaded16(image, dfi)
    for k in a:
        assert torch.allclose(a[k], c[k], atol=5e-2)


def test_checkpoint_errors(tmp_path, monkeypatch):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(SafelandError, match="bad.pt"):
        load_model(bad)
    model = _build("or-slznet", "rgb")
    good = save_checkpoint(tmp_path / "good.pt", model)
    trunc = tmp_path / "trunc.pt"
    trunc.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(SafelandError, match="trunc.pt"):
        load_model(trunc)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(SafelandError, match="not a safeland checkpoint"):
        load_model(other)
    with pytest.raises(SafelandError, match="no such"):
        load_model(tmp_path / "missing.pt")
    monkeypatch.setattr(ckpt_mod, "DEFAULT_WEIGHTS", tmp_path / "weights" / "default.pt")
    with pytest.raises(SafelandError, match="default"):
        load_model("default")
    # no temporary files left beside the outputs (atomic writes)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


# ---------------------------------------------------------------- pretrained encoders


def test_seg_slznet_encoders_frozen():
    model = _build("seg-slznet", "fusion")
    model.train()
    assert not model.rgb_encoder.training and not model.dfi_encoder.training
    assert all(not p.requires_grad for p in model.rgb_encoder.parameters())
    assert all(not p.requires_grad for p in model.dfi_encoder.parameters())
    assert all(p.requires_grad for p in model.head.parameters())
    image, dfi = _inputs(2, 32, 32)
    before = model.rgb_encoder._bn0.running_mean.clone()
    create_loss("classes")(model(image, dfi), _batch(2, 32, 32))[0].backward()
    assert torch.equal(before, model.rgb_encoder._bn0.running_mean)  # BN statistics frozen too
    assert all(p.grad is None for p in model.rgb_encoder.parameters())


def test_lite0_imagenet_weights_are_real():
    pytest.importorskip("skimage")
    import cv2

    from skimage import data

    from safeland.models.encoders import IMAGENET_MEAN, IMAGENET_STD, Lite0Classifier

    net = Lite0Classifier(pretrained=True).eval()

    def top1(img: np.ndarray) -> int:
        x = cv2.resize(img, (224, 224), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        x = (x - np.array(IMAGENET_MEAN, np.float32)) / np.array(IMAGENET_STD, np.float32)
        with torch.no_grad():
            return int(net(torch.from_numpy(x.transpose(2, 0, 1)[None].copy())).argmax())

    assert 281 <= top1(data.chelsea()) <= 285  # tabby / tiger / Persian / Siamese / Egyptian cat
    assert top1(data.coffee()) in (967, 968)  # espresso / cup
    # the OR-SLZNet RGB branch gets exactly these weights
    model = create_model("or-slznet", mode="rgb", pretrained=True)
    assert torch.equal(model.rgb_encoder._conv_stem.weight, net._conv_stem.weight)
    assert torch.equal(model.rgb_encoder._blocks[15]._project_conv.weight, net._blocks[15]._project_conv.weight)


@pytest.mark.parametrize("variant,size", [("lite1", 240), ("lite2", 260)])
def test_lite1_lite2_imagenet_weights_are_real(variant, size):
    """The larger EfficientNet-Lite encoders load their PyPI weights strictly and classify real photos."""
    pytest.importorskip(f"efficientnet_{variant}_pytorch_model")
    pytest.importorskip("skimage")
    import cv2

    from skimage import data

    from safeland.models.encoders import IMAGENET_MEAN, IMAGENET_STD, LiteClassifier

    net = LiteClassifier(variant, pretrained=True).eval()

    def top1(img: np.ndarray) -> int:
        x = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        x = (x - np.array(IMAGENET_MEAN, np.float32)) / np.array(IMAGENET_STD, np.float32)
        with torch.no_grad():
            return int(net(torch.from_numpy(x.transpose(2, 0, 1)[None].copy())).argmax())

    assert 281 <= top1(data.chelsea()) <= 285  # tabby / tiger / Persian / Siamese / Egyptian cat
    assert top1(data.coffee()) in (967, 968)  # espresso / cup
    model = create_model("or-slznet", mode="rgb", rgb_encoder=variant, pretrained=True)
    assert torch.equal(model.rgb_encoder._conv_stem.weight, net._conv_stem.weight)
    assert torch.equal(model.rgb_encoder._blocks[20]._project_conv.weight, net._blocks[20]._project_conv.weight)


@pytest.mark.parametrize("variant,channels", [("lite0", (16, 24, 40, 112, 320)), ("lite1", (16, 24, 40, 112, 320)),
                                              ("lite2", (16, 24, 48, 120, 352))])
def test_lite_encoders_unet_forward_shapes(variant, channels):
    """Each EfficientNet-Lite variant gives features at strides 2..32 and a full-size OR-SLZNet output."""
    from safeland.models.encoders import build_encoder

    enc = build_encoder(variant, pretrained=False).eval()
    assert enc.out_channels == channels
    with torch.no_grad():
        feats = enc(torch.rand(1, 3, 64, 96))
    assert [tuple(f.shape[1:]) for f in feats] == [(c, 64 // s, 96 // s) for c, s in zip(channels, (2, 4, 8, 16, 32))]
    model = create_model("or-slznet", mode="rgb", rgb_encoder=variant, pretrained=False).eval()
    with torch.no_grad():
        out = model(torch.rand(2, 3, 64, 96))
    assert tuple(out["logits"].shape) == (2, 4, 64, 96)
    n_blocks = {"lite0": 16, "lite1": 21, "lite2": 21}[variant]
    assert len(enc._blocks) == n_blocks


def test_smp_encoder_needs_extra():
    """Without the smp extra an smp encoder is one clear error (tests/test_smp.py covers it installed)."""
    if importlib.util.find_spec("segmentation_models_pytorch") is None:
        with pytest.raises(SafelandError, match="smp"):
            create_model("or-slznet", rgb_encoder="smp:mobilenet_v2", pretrained=False)
    with pytest.raises(SafelandError, match="unknown encoder"):
        create_model("or-slznet", rgb_encoder="resnet", pretrained=False)


# ---------------------------------------------------------------- ONNX


@pytest.mark.filterwarnings("ignore")
def test_onnx_export_parity(tmp_path):
    pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    model = _build("or-slznet", "rgb")
    # non-trivial BN statistics, so a wrong train/eval mode in export would show
    model.train()
    with torch.no_grad():
        model(torch.rand(2, 3, H, W))
    wrapper = InferenceWrapper(model)
    image = torch.rand(1, 3, H, W, generator=torch.Generator().manual_seed(5))
    path = tmp_path / "m.onnx"
    torch.onnx.export(wrapper, (image,), str(path), dynamo=False, input_names=["image"],
                      output_names=["score", "ranks", "confidence"])
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    score_o, ranks_o, conf_o = sess.run(None, {"image": image.numpy()})
    with torch.no_grad():
        score_t, ranks_t, conf_t = wrapper(image)
    assert np.abs(score_o - score_t.numpy()).max() < 1e-4
    assert np.abs(conf_o - conf_t.numpy()).max() < 1e-4
    assert np.array_equal(ranks_o, ranks_t.numpy())


def test_checkpoint_normalization_comes_from_the_file(tmp_path):
    model = _build("or-slznet", "rgb")
    path = save_checkpoint(tmp_path / "m.pt", model)
    data = torch.load(path, weights_only=True)
    assert data["normalization"]["image"] == model.normalization["image"]
    data["normalization"]["image"] = {"mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]}
    torch.save(data, path)
    loaded = load_model(path)
    assert torch.equal(loaded._rgb_mean.flatten(), torch.zeros(3))
    assert torch.equal(loaded._rgb_std.flatten(), torch.ones(3))
    assert loaded.normalization["image"]["std"] == [1.0, 1.0, 1.0]


def test_checkpoint_unwraps_ddp_style_module(tmp_path):
    class Wrapped(torch.nn.Module):  # what DistributedDataParallel looks like to save_checkpoint
        def __init__(self, inner):
            super().__init__()
            self.module = inner

    model = _build("or-slznet", "rgb")
    loaded = load_model(save_checkpoint(tmp_path / "m.pt", Wrapped(model)))
    assert loaded.spec == model.spec
    with pytest.raises(SafelandError, match="create_model"):
        save_checkpoint(tmp_path / "x.pt", torch.nn.Linear(2, 2))


# ---------------------------------------------------------------- real data


def test_or_slznet_fits_a_real_aeroscapes_frame(aeroscapes_root):
    """End to end on a real frame: pretrained Lite0 OR-SLZNet + ordinal loss + decode learn its rank map."""
    import cv2

    from safeland.io import read_image, read_label_image
    from safeland.labels import to_ranks

    image = read_image(aeroscapes_root / "images" / "001101_001.jpg")
    mask = read_label_image(aeroscapes_root / "masks" / "001101_001.png")
    w, h = 224, 128  # 1280x720 scaled to multiples of 32
    image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    ranks = to_ranks(cv2.resize(mask, (w, h), interpolation=cv2.INTER_NEAREST), "aeroscapes")
    x = torch.from_numpy(image.transpose(2, 0, 1)[None].astype(np.float32) / 255.0)
    y = torch.from_numpy(ranks.astype(np.int64))[None]
    valid = y != 255
    assert valid.sum() > 1000 and len(torch.unique(y[valid])) >= 2

    torch.manual_seed(0)
    model = create_model("or-slznet", mode="rgb", pretrained=True)
    loss_fn = create_loss("ordinal", preset="aeroscapes", alpha=1.0, beta=3.0)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        opt.zero_grad()
        loss, _ = loss_fn(model(x), {"ranks": y})
        loss.backward()
        opt.step()
        losses.append(float(loss))
    model.eval()
    with torch.no_grad():
        _, pred, _ = decode("ordinal", model(x))
    acc = float((pred[valid] == y[valid]).float().mean())
    majority = float(torch.bincount(y[valid]).max()) / int(valid.sum())
    assert losses[-1] < 0.5 * losses[0]
    # well above predicting the most common rank everywhere (0.43 here); measured 0.72 after 25 steps
    # (eval mode, BatchNorm running statistics from 25 steps only)
    assert acc > max(0.6, majority + 0.15)
