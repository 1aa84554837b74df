"""LocalMotionFill: the CNN CVAE over LEMO's 4-channel motion image (SAGA Sec. 3.2 / appendix).

Input image I (B, 4, H, T), H = 3N + n (N markers, n = 4 foot contacts), and the condition image
I_c (I with the in-between frames of channel 0 zeroed). The encoder sees [I, I_c] and gives the
latent z_m; a condition encoder with the same strided convolutions gives multi-scale features of
I_c that the decoder (upsampling convolutions with skip connections, as LEMO's encoder/decoder) fuses
with z_m. Output: channel 0, i.e. the normalized local markers (3N rows; added to the linear blend
of the two known endpoint columns) and foot-contact logits (n rows).

`deterministic=True` gives the paper's CNN-AE baseline: same networks, no latent (z = 0, no KL).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from saga.motion.representation import endpoint_interp


def _conv(cin, cout, stride):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.LeakyReLU(0.2))


class Down(nn.Module):
    """Strided conv stack: (B, cin, H, T) -> features at 1/2, 1/4, 1/8, 1/16 resolution."""

    def __init__(self, cin: int, widths):
        super().__init__()
        layers, c = [], cin
        for w in widths:
            layers.append(_conv(c, w, 2))
            c = w
        self.layers = nn.ModuleList(layers)

    def forward(self, x):
        feats = []
        for layer in self.layers:
            x = layer(x)
            feats.append(x)
        return feats


class LocalMotionFill(nn.Module):
    def __init__(self, frames: int = 61, n_markers: int = 79, n_contact: int = 4, latent: int = 128,
                 widths=(8, 16, 32, 64), deterministic: bool = False):
        super().__init__()
        self.frames, self.n_markers, self.n_contact, self.latent = frames, n_markers, n_contact, latent
        self.deterministic = deterministic
        self.H = 3 * n_markers + n_contact
        widths = tuple(widths)
        self.widths = widths
        # spatial size after the strided stack
        h, t = self.H, frames
        self.sizes = []
        for _ in widths:
            h, t = (h + 1) // 2, (t + 1) // 2
            self.sizes.append((h, t))
        flat = widths[-1] * h * t
        # CoordConv: two channels with the normalized row and frame index, so the convolutions know
        # where in the image (which marker row, which frame) they are
        self.register_buffer("coords", torch.stack(torch.meshgrid(
            torch.linspace(-1, 1, self.H), torch.linspace(-1, 1, frames), indexing="ij"))[None])
        if not deterministic:
            self.enc = Down(8 + 2, widths)
            self.mu, self.logvar = nn.Linear(flat, latent), nn.Linear(flat, latent)
            self.z_in = nn.Linear(latent, flat)
        self.cond = Down(4 + 2, widths)
        # a fully connected bottleneck on the condition features mixes information across the whole clip
        self.cond_fc = nn.Sequential(nn.Linear(flat, 256), nn.LeakyReLU(0.2), nn.Linear(256, flat))
        ups = []
        rev = list(widths[::-1])
        c = rev[0] * 2  # bottleneck: [z map, cond feature]
        for k in range(1, len(rev)):
            ups.append(_conv(c, rev[k], 1))
            c = rev[k] * 2  # upsampled + skip
        self.ups = nn.ModuleList(ups)
        # half resolution -> 4 channels -> pixel shuffle to one full-resolution channel (a 1-channel
        # full-resolution conv is very slow on CPU)
        self.top = _conv(c, widths[0], 1)
        self.final = nn.Conv2d(widths[0], 4, 3, 1, 1)
        # variance-preserving init: with PyTorch's default, activations shrink ~0.6x per layer and the
        # ten-layer path to the output starts (and long stays) almost dead
        for mod in self.modules():
            if isinstance(mod, (nn.Conv2d, nn.Linear)):
                nn.init.kaiming_normal_(mod.weight, a=0.2, nonlinearity="leaky_relu")
                nn.init.zeros_(mod.bias)
        nn.init.zeros_(self.final.weight)
        nn.init.zeros_(self.final.bias)

    def encode(self, img, cimg):
        h = self.enc(torch.cat([img, cimg, self.coords.expand(img.shape[0], -1, -1, -1)], 1))[-1].flatten(1)
        return self.mu(h), self.logvar(h).clamp(-10, 10)

    def decode(self, z, cimg):
        """z (B, latent) or None, cimg (B, 4, H, T) -> (markers (B, 3N, T) normalized, contact logits (B, n, T))."""
        feats = self.cond(torch.cat([cimg, self.coords.expand(cimg.shape[0], -1, -1, -1)], 1))
        f = feats[-1]
        f = f + self.cond_fc(f.flatten(1)).view_as(f)
        zmap = torch.zeros_like(f) if z is None else self.z_in(z).view_as(f)
        x = torch.cat([zmap, f], 1)
        for k, up in enumerate(self.ups):
            x = up(x)
            skip = feats[-2 - k]
            x = torch.cat([F.interpolate(x, size=skip.shape[-2:], mode="nearest"), skip], 1)
        x = F.pixel_shuffle(self.final(self.top(x)), 2)  # (B, 1, 2h, 2t) >= (H, T)
        out = x[:, 0, : cimg.shape[2], : cimg.shape[3]]  # (B, H, T)
        nm = 3 * self.n_markers
        markers = endpoint_interp(cimg, self.n_contact) + out[:, :nm]
        return markers, out[:, nm:]

    def forward(self, img, cimg):
        if self.deterministic:
            m, c = self.decode(None, cimg)
            return m, c, None, None
        mu, logvar = self.encode(img, cimg)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
        m, c = self.decode(z, cimg)
        return m, c, mu, logvar

    def sample(self, cimg, generator: torch.Generator | None = None):
        if self.deterministic:
            return self.decode(None, cimg)
        z = torch.randn(cimg.shape[0], self.latent, generator=generator).to(cimg)
        return self.decode(z, cimg)
