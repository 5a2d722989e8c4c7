"""Fully convolutional dilated residual network g for pixel actions (thesis 4.3, DRN-C-26-like).

Layout after Yu, Koltun and Funkhouser, "Dilated Residual Networks" (2017), variant C with 26
layers, with the thesis's two changes: at most 32 channels, and only two stride-2 stages, so the
feature maps stay at ``R/4`` (28 x 28 for 112 px):

=====  ==========================================  ========  ==========
level  layers                                      channels  resolution
=====  ==========================================  ========  ==========
stem   conv 7x7                                    16        R
1      1 residual block                            16        R
2      1 residual block, stride 2                  32        R/2
3      2 residual blocks, the first stride 2       32        R/4
4      2 residual blocks (DRN-C's stride removed)  32        R/4
5      2 residual blocks, dilation 2               32        R/4
6      2 residual blocks, dilation 4               32        R/4
7      1 block without residual, dilation 2        32        R/4
8      1 block without residual, dilation 1        32        R/4
head   conv 1x1 to 2K, bilinear upsampling x4      2K        R
=====  ==========================================  ========  ==========

A block is two 3x3 convs; 1 + 2 * 12 + 1 = 26 weight layers, as in DRN-C-26. Every conv is
followed by batch norm and ReLU (inside a residual block ReLU comes after the sum). The head gives ``K`` logits per pixel for each of the two hand states; the state's hand
state selects one group before upsampling, so one forward pass scores all ``R*R`` pixel actions.
Levels 7 and 8 are DRN-C's "degridding" layers against dilation artefacts.

Beyond the thesis, ``global_context`` inserts between level 8 and the head two 1x1 conv layers
over each pixel's features concatenated with their mean over the whole map. With the row /
column channels this makes a scene's moments available at every pixel: with three pucks at
``p_a, p_b, p_c`` and the sums ``S1 = sum p``, ``S2 = sum |p|^2``, the distance between the two
pucks a pick at ``p_a`` leaves is ``|p_b - p_c|^2 = 2 (S2 - |p_a|^2) - |S1 - p_a|^2``, a
quadratic function of local and global features, which component's reference partition needs
(whether the pucks left can be joined by one placement) and a local conv stack finds hard.
``context_products`` also hands those layers the product of each pixel's features with their
mean (a FiLM-like bilinear term, Perez et al. 2018): the cross term ``S1 . p_a`` of that distance
is a product of a global and a local feature, which two narrow ReLU layers can only approximate.

Beyond the thesis, ``scene_attention`` inserts one pre-norm transformer block (Vaswani et al.
2017) over the ``R/4 x R/4`` feature positions after level 8: every position attends to every
other, so a pick's pixel can gather the features of the other pucks by what they are (softmax
weights), not only their area-weighted mean. The relation component's pick blocks need is one
between the two pucks a pick leaves, which a mean over the map carries only through moments.

Beyond the thesis, ``scene_relations`` gives the context layers what a relation network (Santoro
et al. 2017) computes over the feature positions pooled to ``R/8 x R/8``: for every position ``i``
the mean over positions ``j`` of a learned function of the pair, ``L_i = mean_j phi(x_i, x_j,
c_j - c_i)`` (``c``: the cell centres), and the scene's mean of those, ``G = mean_i L_i``. A pick
blocked on whether the two pucks it leaves can be joined needs the relation of a pair that does not
contain the pick: with ``phi`` an indicator of "two pucks closer than d", ``G`` counts every
close pair and ``L_i`` the ones the pick's puck is in, so their difference is the pair left. The
mean over the map holds that pair only through moments; pooled attention only through weighted
sums of identical pucks' features.

Beyond the thesis, ``input_pool`` averages the height map over ``p x p`` pixels before the stem
and upsamples the logits from ``R/(4p)`` straight back to ``R``: every pixel action is still
scored, for about ``1/p^2`` of the compute. It is for worlds rendered finer than g needs (Table
4.1's 112 px, where the same 1500 steps buy g less accuracy than at 56 px; REPRODUCTION.md).

Beyond the thesis, ``fine_head`` scores every pixel at ``R``: the head's input, upsampled
bilinearly from ``R/4``, is concatenated with level 1's full-resolution features and refined by one
3x3 conv (16 channels) before the 1x1 head. The thesis's head interpolates logits of 4 x 4-pixel
cells, so a block's edge (a puck's rim at 3-5 px radius) is drawn from a few cells; g's excess
error over what the input allows lies within 1 px of where a block changes (REPRODUCTION.md,
"The classifier g"). About 6% more compute at 56 px.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.utils.fusion import fuse_conv_bn_eval

from abstraction.classifiers.base import ClassifierError
from abstraction.classifiers.training import TorchClassifier, TrainConfig

MAX_CHANNELS = 32
"""Channel cap of the thesis's DRN (the original grows to 512)."""


def _conv_bn_relu(cin: int, cout: int, k: int = 3, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    pad = dilation * (k - 1) // 2
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride=stride, padding=pad, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class BasicBlock(nn.Module):
    """Two 3x3 convs with a skip connection (1x1 strided projection when the shape changes);
    ``residual=False`` drops the skip (DRN-C's degridding levels 7 and 8)."""

    def __init__(self, cin: int, cout: int, stride: int = 1, dilation: int = 1,
                 residual: bool = True) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=dilation, dilation=dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.residual = residual
        self.skip: nn.Module = nn.Identity()
        if residual and (stride != 1 or cin != cout):
            self.skip = nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)), inplace=True)
        y = self.bn2(self.conv2(y))
        if self.residual:
            y = y + self.skip(x)
        return F.relu(y, inplace=True)


class SceneAttention(nn.Module):
    """One pre-norm transformer block over a feature map's positions: ``(B, C, H, W) -> (B, C, H, W)``
    (multi-head self-attention, then a two-layer MLP, each with a residual connection)."""

    def __init__(self, channels: int, heads: int = 4) -> None:
        super().__init__()
        if channels % heads:
            raise ClassifierError(f"scene attention needs channels divisible by {heads} heads, got {channels}")
        self.norm1 = nn.LayerNorm(channels)
        self.attention = nn.MultiheadAttention(channels, heads, batch_first=True)
        self.norm2 = nn.LayerNorm(channels)
        self.mlp = nn.Sequential(nn.Linear(channels, 2 * channels), nn.ReLU(inplace=True),
                                 nn.Linear(2 * channels, channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        tokens = x.flatten(2).transpose(1, 2)  # (B, H*W, C)
        q = self.norm1(tokens)
        tokens = tokens + self.attention(q, q, q, need_weights=False)[0]
        tokens = tokens + self.mlp(self.norm2(tokens))
        return tokens.transpose(1, 2).reshape(b, c, h, w)


class SceneRelations(nn.Module):
    """Pairwise relations over a feature map's positions: ``(B, C, H, W) -> (B, 2h, H, W)``.

    The map is average-pooled by ``pool`` to ``N`` cells; for each pair of cells ``(i, j)``
    ``phi = relu(W2 relu(A x_i + B x_j + D (c_j - c_i)) + b2)`` (``c``: cell centres in [-1, 1]),
    ``L_i = mean_j phi``; the output is ``L`` upsampled back to ``H x W`` (nearest) beside the
    scene mean ``G = mean_i L_i`` at every position. Cost: ``N^2`` pairs of an ``h x h`` layer per
    image (2401 at 56 px with ``pool`` 2)."""

    def __init__(self, channels: int, hidden: int = 32, pool: int = 2) -> None:
        super().__init__()
        if hidden < 1 or pool < 1:
            raise ClassifierError(f"scene relations need hidden >= 1 and pool >= 1, got {hidden} and {pool}")
        self.pool = pool
        self.hidden = hidden
        self.first = nn.Linear(channels, hidden)
        self.second = nn.Linear(channels, hidden, bias=False)
        self.offset = nn.Linear(2, hidden, bias=False)
        self.out = nn.Linear(hidden, hidden)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        cells = F.avg_pool2d(x, self.pool, ceil_mode=True) if self.pool > 1 else x
        ph, pw = cells.shape[-2:]
        tokens = cells.flatten(2).transpose(1, 2)  # (B, N, C)
        ys = torch.linspace(-1.0, 1.0, ph, device=x.device, dtype=tokens.dtype)
        xs = torch.linspace(-1.0, 1.0, pw, device=x.device, dtype=tokens.dtype)
        centres = torch.stack(torch.meshgrid(ys, xs, indexing="ij"), dim=-1).reshape(-1, 2)  # (N, 2)
        offsets = self.offset(centres[None, :, :] - centres[:, None, :])  # (N_i, N_j, h): c_j - c_i
        pair = self.first(tokens)[:, :, None, :] + self.second(tokens)[:, None, :, :] + offsets
        local = F.relu(self.out(F.relu(pair))).mean(dim=2)  # (B, N, h)
        scene = local.mean(dim=1, keepdim=True).expand_as(local)
        maps = torch.cat([local, scene], dim=-1).transpose(1, 2).reshape(b, 2 * self.hidden, ph, pw)
        return F.interpolate(maps, size=(h, w), mode="nearest") if (ph, pw) != (h, w) else maps


class DRN(nn.Module):
    """``(images (B,1,R,R), holding (B,)) -> logits (B, R*R, K)`` (row-major pixels); ``R % 4 == 0``."""

    # Class-level defaults: a DRN pickled before an option existed (a cached OPI partition's g)
    # unpickles without the instance attribute and must run as it was trained.
    coord_channels: bool = False
    global_context: bool = False
    context_products: bool = False
    scene_attention: bool = False
    scene_relations: bool = False
    relation_pool: int = 2
    input_pool: int = 1
    fine_head: bool = False

    def __init__(self, num_classes: int, channels: int = MAX_CHANNELS, in_channels: int = 1,
                 coord_channels: bool = False, global_context: bool = False, input_pool: int = 1,
                 context_products: bool = False, scene_attention: bool = False,
                 scene_relations: bool = False, relation_pool: int = 2, fine_head: bool = False) -> None:
        super().__init__()
        check_architecture(channels, input_pool, global_context, context_products, scene_relations,
                           relation_pool)
        self.coord_channels = coord_channels
        self.global_context = global_context
        self.context_products = context_products
        self.scene_attention = scene_attention
        self.scene_relations = scene_relations
        self.relation_pool = int(relation_pool)
        self.input_pool = int(input_pool)
        self.fine_head = fine_head
        if num_classes < 1:
            raise ClassifierError(f"num_classes must be >= 1, got {num_classes}")
        self.num_classes = num_classes
        c1 = min(16, channels)
        c = channels
        self.stem = _conv_bn_relu(in_channels + (2 if coord_channels else 0), c1, k=7)
        self.level1 = BasicBlock(c1, c1)
        self.level2 = BasicBlock(c1, c, stride=2)
        self.level3 = nn.Sequential(BasicBlock(c, c, stride=2), BasicBlock(c, c))
        self.level4 = nn.Sequential(BasicBlock(c, c), BasicBlock(c, c))
        self.level5 = nn.Sequential(BasicBlock(c, c, dilation=2), BasicBlock(c, c, dilation=2))
        self.level6 = nn.Sequential(BasicBlock(c, c, dilation=4), BasicBlock(c, c, dilation=4))
        self.level7 = BasicBlock(c, c, dilation=2, residual=False)
        self.level8 = BasicBlock(c, c, residual=False)
        self.attention: nn.Module = SceneAttention(c) if scene_attention else nn.Identity()
        self.relations: nn.Module = SceneRelations(c, pool=self.relation_pool) if scene_relations else nn.Identity()
        context_in = (3 if context_products else 2) * c + (2 * self.relations.hidden if scene_relations else 0)
        self.context = (nn.Sequential(_conv_bn_relu(context_in, c, k=1), _conv_bn_relu(c, c, k=1))
                        if global_context else nn.Identity())
        # fine_head: the R/4 features upsampled and refined with level 1's full-resolution ones, so a
        # block's edge is drawn per pixel rather than by interpolating 4 x 4-pixel cells
        self.refine: nn.Module = _conv_bn_relu(c + c1, c1) if fine_head else nn.Identity()
        self.head = nn.Conv2d(c1 if fine_head else c, 2 * num_classes, 1)

    def score_maps(self, images: torch.Tensor, holding: torch.Tensor) -> torch.Tensor:
        """``(B, K, R, R)`` logit maps of the state's hand state."""
        b, _, r, w = images.shape
        side = 4 * self.input_pool
        if r % side or w % side:
            raise ClassifierError(f"DRN input side must be divisible by {side} (4 x input_pool), got {r}x{w}")
        if self.input_pool > 1:
            images = F.avg_pool2d(images, self.input_pool)
        if self.coord_channels:  # where a pixel is, for goals that depend on where pucks lie (Liu et al. 2018)
            pr, pw = images.shape[-2:]
            ys = torch.linspace(-1.0, 1.0, pr, device=images.device, dtype=images.dtype)
            xs = torch.linspace(-1.0, 1.0, pw, device=images.device, dtype=images.dtype)
            grid = torch.stack(torch.meshgrid(ys, xs, indexing="ij")).expand(b, 2, pr, pw)
            images = torch.cat([images, grid], dim=1)
        x = self.stem(images)
        x = full = self.level1(x)
        for level in (self.level2, self.level3, self.level4, self.level5, self.level6, self.level7, self.level8):
            x = level(x)
        if self.scene_attention:
            x = self.attention(x)
        if self.global_context:
            mean = x.mean(dim=(2, 3), keepdim=True).expand_as(x)
            parts = [x, mean, x * mean] if self.context_products else [x, mean]
            if self.scene_relations:
                parts.append(self.relations(x))
            x = self.context(torch.cat(parts, dim=1))
        if self.fine_head:
            x = F.interpolate(x, size=full.shape[-2:], mode="bilinear", align_corners=False)
            x = self.refine(torch.cat([x, full], dim=1))
        z = self.head(x).view(b, 2, self.num_classes, x.shape[-2], x.shape[-1])
        z = z[torch.arange(b, device=z.device), holding.long()]  # (B, K, R/4, R/4), or (B, K, R, R) fine
        return z if z.shape[-2:] == (r, w) else F.interpolate(z, size=(r, w), mode="bilinear", align_corners=False)

    def fit_key_options(self) -> dict[str, int]:
        """What the fit cache's key needs beyond the weights: ``input_pool`` changes the function
        without changing a parameter (empty at the default, so earlier keys stand)."""
        options = {"input_pool": self.input_pool} if self.input_pool != 1 else {}
        if self.scene_relations and self.relation_pool != 2:
            options["relation_pool"] = self.relation_pool
        return options

    def forward(self, images: torch.Tensor, holding: torch.Tensor) -> torch.Tensor:
        z = self.score_maps(images, holding)
        return z.flatten(2).transpose(1, 2)  # (B, R*R, K), action = row * R + col


def check_architecture(channels: int, input_pool: int, global_context: bool, context_products: bool,
                       scene_relations: bool, relation_pool: int = 2) -> None:
    """Raise :class:`ClassifierError` naming the first of the DRN's options that is out of range or
    needs another that is off (one rule for :class:`DRN` and :class:`DRNClassifier`)."""
    if not 1 <= channels <= MAX_CHANNELS:
        raise ClassifierError(f"DRN channels must be in [1, {MAX_CHANNELS}], got {channels}")
    if int(input_pool) != input_pool or input_pool < 1:
        raise ClassifierError(f"input_pool must be an integer >= 1, got {input_pool!r}")
    if int(relation_pool) != relation_pool or relation_pool < 1:
        raise ClassifierError(f"relation_pool must be an integer >= 1, got {relation_pool!r}")
    for name, on in (("context_products", context_products), ("scene_relations", scene_relations)):
        if on and not global_context:
            raise ClassifierError(f"{name} needs global_context (its features are the context layers' input)")


def fold_batch_norms(model: nn.Module) -> nn.Module:
    """An inference copy of ``model`` (eval mode) with every batch norm that follows a conv
    folded into that conv's weights and bias: the same function, without the batch norms'
    memory traffic (projection scores every pixel of every state)."""
    fused = copy.deepcopy(model).eval()
    for module in fused.modules():
        if isinstance(module, BasicBlock):
            module.conv1, module.bn1 = fuse_conv_bn_eval(module.conv1, module.bn1), nn.Identity()
            module.conv2, module.bn2 = fuse_conv_bn_eval(module.conv2, module.bn2), nn.Identity()
        if isinstance(module, nn.Sequential):
            layers = list(module)
            for i in range(len(layers) - 1):
                if isinstance(layers[i], nn.Conv2d) and isinstance(layers[i + 1], nn.BatchNorm2d):
                    module[i], module[i + 1] = fuse_conv_bn_eval(layers[i], layers[i + 1]), nn.Identity()
    return fused


class DRNClassifier(TorchClassifier):
    """Pixel-action classifier g: :class:`DRN` trained by :func:`train_pairs`.

    Args:
        num_actions: ``R*R`` for ``R x R`` height maps (row-major pixel actions).
        config: training settings (default :meth:`default_config`; thesis scale is
            ``TrainConfig.thesis_drn()``, or pass ``thesis_scale=True``).
        channels: channel cap (<= 32).
        thesis_scale: use ``TrainConfig.thesis_drn()`` when ``config`` is None.
        coord_channels: add two input channels holding each pixel's row and column in [-1, 1]
            (beyond the thesis: component and stairs depend on where pucks are relative to each
            other; registered as the classifier kind ``drn_coord``).
        global_context: add the global-context layers before the head (module docstring; beyond
            the thesis; with ``coord_channels`` registered as the kind ``drn_context``).
        symmetric: use the table's symmetries twice (beyond the thesis; the kind ``drn_d4``):
            train on D4-augmented pairs (``TrainConfig.augment="d4"``, whatever ``config`` says)
            and predict by the vote of the eight symmetric images (``symmetry_votes``).
        input_pool: average the height map over ``input_pool x input_pool`` pixels before the
            network (beyond the thesis; with ``drn_context``'s options the kind
            ``drn_context_pool2``); R must be divisible by ``4 * input_pool``.
        context_products: give the global-context layers each pixel's features times their mean
            as well (module docstring; beyond the thesis; the kind ``drn_context_product``);
            needs ``global_context``.
        scene_attention: one self-attention block over the feature positions before the head
            (module docstring; beyond the thesis; with ``drn_context``'s options the kind
            ``drn_context_attention``).
        scene_relations: pairwise relations over the pooled feature positions as further
            context-layer inputs (module docstring; beyond the thesis; with ``drn_context``'s
            options the kind ``drn_context_relation``); needs ``global_context``.
        relation_pool: the relations' pooling of the feature positions (2: ``R/8 x R/8`` cells;
            1: every ``R/4`` position, the kind ``drn_context_relation_fine``, 16x the pairs).
        fine_head: score every pixel from the ``R/4`` features upsampled and refined with the
            full-resolution features of level 1 (one 3 x 3 conv), instead of interpolating
            ``R/4`` logits (beyond the thesis; with ``drn_context``'s options the kind
            ``drn_context_fine``).
    """

    def __init__(self, num_actions: int, config: TrainConfig | None = None, *,
                 channels: int = MAX_CHANNELS, thesis_scale: bool = False, coord_channels: bool = False,
                 global_context: bool = False, symmetric: bool = False, input_pool: int = 1,
                 context_products: bool = False, scene_attention: bool = False,
                 scene_relations: bool = False, relation_pool: int = 2, fine_head: bool = False) -> None:
        if config is None and thesis_scale:
            config = TrainConfig.thesis_drn()
        if symmetric:
            config = replace(config if config is not None else self.default_config(), augment="d4")
        super().__init__(num_actions, config)
        self.symmetry_votes = symmetric
        check_architecture(channels, input_pool, global_context, context_products, scene_relations,
                           relation_pool)
        self.channels = channels
        self.coord_channels = coord_channels
        self.global_context = global_context
        self.context_products = context_products
        self.scene_attention = scene_attention
        self.scene_relations = scene_relations
        self.relation_pool = int(relation_pool)
        self.input_pool = int(input_pool)
        self.fine_head = fine_head

    @classmethod
    def default_config(cls) -> TrainConfig:
        # Momentum SGD as in the thesis (batch-normalised nets train faster with it than with
        # Adam in short runs), at a CPU-sized step count.
        return TrainConfig(steps=200, batch_size=64, optimizer="sgd", learning_rate=0.05, momentum=0.9,
                           eval_every=25, eval_batch_states=16)

    def check_resolution(self, resolution: int) -> None:
        if resolution * resolution != self.num_actions:
            raise ClassifierError(
                f"DRNClassifier with {self.num_actions} actions needs R*R = {self.num_actions}, "
                f"got {resolution} x {resolution} height maps"
            )
        side = 4 * self.__dict__.get("input_pool", 1)
        if resolution % side:
            raise ClassifierError(f"height map side must be divisible by {side} (4 x input_pool), got {resolution}")

    def __getstate__(self) -> dict[str, object]:
        state = super().__getstate__()
        state.pop("_folded", None)  # a copy of the model, remade from it on the first prediction
        return state

    def inference_model(self) -> nn.Module:
        """The fitted DRN with its batch norms folded into the convs (cached until the next fit)."""
        assert self.model is not None
        cached = self.__dict__.get("_folded")
        if cached is None or cached[0] is not self.model:
            self._folded = (self.model, fold_batch_norms(self.model))
        return self._folded[1]

    def build_model(self, resolution: int, num_classes: int) -> nn.Module:
        # .get: classifiers pickled before an option existed load with it off
        return DRN(num_classes, channels=self.channels, coord_channels=self.__dict__.get("coord_channels", False),
                   global_context=self.__dict__.get("global_context", False),
                   context_products=self.__dict__.get("context_products", False),
                   scene_attention=self.__dict__.get("scene_attention", False),
                   scene_relations=self.__dict__.get("scene_relations", False),
                   relation_pool=self.__dict__.get("relation_pool", 2),
                   input_pool=self.__dict__.get("input_pool", 1), fine_head=self.__dict__.get("fine_head", False))
