"""Zeroth-order entropy model of predicting a wavelet's detail coefficients
from the approximation of the same split (a lifting predict step applied
after the transform, for coding only, as common/coding/haar_prediction.h
does for Haar).

Usage: python3 model.py VIEW.pfm [J=3]

For each transform: a J-level separable 2-D periodic DWT of the view (rows,
then columns of both halves), every band quantised by a deadzone quantiser
of step s / g (g the band's synthesis gain, the L2 norm of the image of a
unit coefficient: equal steps then cost equal image error), midpoint
reconstruction, and the bytes of an ideal coder of each band's quantised
values (zeroth-order entropy, no context). The PSNR is over the view's
range scaled to 65535, against the view itself. Printed: bytes over
CDF 9/7's at the same PSNR, 30-75 dB (log bytes interpolated over 64 steps).

Transforms (periodic, so that every split is exact):
  cdf97    the lifting CDF 9/7 (JPEG 2000's irreversible filter)
  haar     (e + o)/sqrt2, (o - e)/sqrt2; haar+SP: d' = d - (s[n+1] - s[n-1])/8,
           the S+P predict (exact for a quadratic)
  spline2  the project's spline2 (synthesis h = [1 2 1]/(2 sqrt2) at -1..1,
           g = [1 -6 10 -6 1]/(12 sqrt2) at -1..3; common/wavelet_filters.cpp),
           its analysis duals exact from the modulation matrix in the DFT domain;
           spline2+mm: d' = d + a f1(s) + b f2(s), f1 = s[n+2] - s[n+1] - s[n] + s[n-1],
           f2 = s[n+3] - s[n+1] - s[n] + s[n-2], (a, b) = (15/256, -7/768) chosen so
           that d' has the 2nd and 4th moments of d removed (exact for polynomials
           up to degree 5 away from the period's ends);
           spline2+LS: (a, b) least-squares fitted to this view's own first split
           (an optimistic bound: a fixed predictor can only do worse).
"""
import sys
import numpy as np


def readpfm(path):
    with open(path, 'rb') as f:
        assert f.readline().strip() == b'Pf', 'grey PFM expected'
        w, h = map(int, f.readline().split())
        s = float(f.readline())
        a = np.frombuffer(f.read(), dtype='<f4' if s < 0 else '>f4').reshape(h, w)
    return a[::-1].astype(np.float64)


r = np.roll
SQ2 = np.sqrt(2.0)


def haar_f(x):
    e, o = x[..., 0::2], x[..., 1::2]
    return (e + o) / SQ2, (o - e) / SQ2


def haar_i(s, d):
    x = np.empty(s.shape[:-1] + (2 * s.shape[-1],))
    x[..., 0::2], x[..., 1::2] = (s - d) / SQ2, (s + d) / SQ2
    return x


A1, A2, A3, A4, K = -1.586134342, -0.05298011854, 0.8829110762, 0.4435068522, 1.149604398


def c97_f(x):
    e, o = x[..., 0::2].copy(), x[..., 1::2].copy()
    o += A1 * (e + r(e, -1, -1)); e += A2 * (o + r(o, 1, -1))
    o += A3 * (e + r(e, -1, -1)); e += A4 * (o + r(o, 1, -1))
    return e * K, o / K


def c97_i(s, d):
    e, o = s / K, d * K
    e -= A4 * (o + r(o, 1, -1)); o -= A3 * (e + r(e, -1, -1))
    e -= A2 * (o + r(o, 1, -1)); o -= A1 * (e + r(e, -1, -1))
    x = np.empty(s.shape[:-1] + (2 * s.shape[-1],))
    x[..., 0::2], x[..., 1::2] = e, o
    return x


def taps_dft(taps, m):
    k = np.arange(m)
    return sum(v * np.exp(-2j * np.pi * k * n / m) for n, v in taps.items())


def spline2_bank(m):
    h = taps_dft({-1: 1, 0: 2, 1: 1}, m) / (2 * SQ2)
    g = taps_dft({-1: 1, 0: -6, 1: 10, 2: -6, 3: 1}, m) / (12 * SQ2)
    kp = (np.arange(m) + m // 2) % m
    det = h * g[kp] - g * h[kp]
    return h, g, np.conj(2 * g[kp] / det), np.conj(-2 * h[kp] / det)


def sp2_f(x):
    m = x.shape[-1]; _, _, ht, gt = spline2_bank(m)
    X = np.fft.fft(x, axis=-1); k = np.arange(m // 2)
    S = (np.conj(ht[k]) * X[..., k] + np.conj(ht[k + m // 2]) * X[..., k + m // 2]) / 2
    D = (np.conj(gt[k]) * X[..., k] + np.conj(gt[k + m // 2]) * X[..., k + m // 2]) / 2
    return np.fft.ifft(S, axis=-1).real, np.fft.ifft(D, axis=-1).real


def sp2_i(s, d):
    m = 2 * s.shape[-1]; h, g, _, _ = spline2_bank(m)
    k = np.arange(m) % (m // 2)
    X = h * np.fft.fft(s, axis=-1)[..., k] + g * np.fft.fft(d, axis=-1)[..., k]
    return np.fft.ifft(X, axis=-1).real


def f1(s): return r(s, -2, -1) - r(s, -1, -1) - s + r(s, 1, -1)
def f2(s): return r(s, -3, -1) - r(s, -1, -1) - s + r(s, 2, -1)


def predicted(f, i, pred):
    """The 1-D split f followed by d' = d + pred(s), and its inverse."""
    return (lambda x: (lambda s, d: (s, d + pred(s)))(*f(x)),
            lambda s, d: i(s, d - pred(s)))


def fwd2(x, f, levels):
    bands, a = [], x
    for _ in range(levels):
        s, d = f(a)
        ls, ld = f(s.T); hs, hd = f(d.T)
        a = ls.T
        bands.append((hs.T, ld.T, hd.T))
    return a, bands


def inv2(a, bands, i):
    for hl, lh, hh in reversed(bands):
        s = i(a.T, lh.T).T; d = i(hl.T, hh.T).T
        a = i(s, d)
    return a


def gains(f, i, levels, n):
    a, b = fwd2(np.zeros((n, n)), f, levels)
    def unit(j, k):
        a2 = np.zeros_like(a); b2 = [tuple(np.zeros_like(t) for t in lv) for lv in b]
        t = a2 if j < 0 else b2[j][k]
        t[t.shape[0] // 2, t.shape[1] // 2] = 1
        return np.sqrt((inv2(a2, b2, i) ** 2).sum())
    return unit(-1, 0), [[unit(j, k) for k in range(3)] for j in range(levels)]


def entropy_bits(q):
    _, c = np.unique(q, return_counts=True)
    p = c / c.sum()
    return -(c * np.log2(p)).sum()


def rate_distortion(x, f, i, levels, steps):
    a, b = fwd2(x, f, levels)
    ga, gb = gains(f, i, levels, x.shape[0])
    out = []
    for st in steps:
        def qz(c, g):
            s = st / g
            q = np.sign(c) * np.floor(np.abs(c) / s)
            return q, np.where(q != 0, np.sign(q) * (np.abs(q) + 0.5) * s, 0)
        qa, ra = qz(a, ga); bits = entropy_bits(qa); rb = []
        for j, lv in enumerate(b):
            row = []
            for k, c in enumerate(lv):
                q, rc = qz(c, gb[j][k]); bits += entropy_bits(q); row.append(rc)
            rb.append(tuple(row))
        mse = ((inv2(ra, rb, i) - x) ** 2).mean()
        out.append((bits / 8, 10 * np.log10(65535 ** 2 / mse)))
    return np.array(out)


def main():
    x = readpfm(sys.argv[1])
    levels = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    x = (x - x.min()) / (x.max() - x.min()) * 65535
    s, d = sp2_f(x)
    feats = np.stack([f1(s).ravel(), f2(s).ravel()], 1)
    ls = np.linalg.lstsq(feats, -d.ravel(), rcond=None)[0]
    mm = (15 / 256, -7 / 768)
    def energy(c): return ((d + c[0] * f1(s) + c[1] * f2(s)) ** 2).sum() / (d ** 2).sum()
    print(f'# {sys.argv[1]}: {x.shape[1]}x{x.shape[0]}, J = {levels}')
    print(f'# spline2 first split, detail energy left by the predictor: mm {energy(mm):.3f}, '
          f'LS (a, b) = ({ls[0]:.5f}, {ls[1]:.5f}) {energy(ls):.3f}')
    transforms = {
        'cdf97': (c97_f, c97_i),
        'haar': (haar_f, haar_i),
        'haar+SP': predicted(haar_f, haar_i, lambda s: -(r(s, -1, -1) - r(s, 1, -1)) / 8),
        'spline2': (sp2_f, sp2_i),
        'spline2+mm': predicted(sp2_f, sp2_i, lambda s: mm[0] * f1(s) + mm[1] * f2(s)),
        'spline2+LS': predicted(sp2_f, sp2_i, lambda s: ls[0] * f1(s) + ls[1] * f2(s)),
    }
    steps = np.geomspace(60000, 0.5, 64)  # PSNR increasing along the list
    rd = {n: rate_distortion(x, f, i, levels, steps) for n, (f, i) in transforms.items()}
    print('psnr_db,' + ','.join(transforms))
    for t in (30, 40, 50, 55, 60, 65, 70, 75):
        b = {n: np.exp(np.interp(t, v[:, 1], np.log(v[:, 0]))) if v[:, 1].min() <= t <= v[:, 1].max() else np.nan
             for n, v in rd.items()}
        print(f'{t},' + ','.join(f'{b[n] / b["cdf97"]:.3f}' for n in transforms))


if __name__ == '__main__':
    main()
