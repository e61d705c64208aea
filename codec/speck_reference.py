"""Pure-Python 3D-SPECK and range coder: the obviously-correct twin of ``c/speck.c``.

Slow (a few thousand decisions a second), for small blocks only. It writes the same bytes
as the C core and decodes the same values, and the tests hold the two together. Read
``c/speck.c`` for the commentary; the structure here follows it line for line.
"""

from __future__ import annotations

import numpy as np

PROB_BITS, PROB_SHIFT, TOP = 12, 5, 1 << 24
SYM_INC, SYM_LIMIT = 24, 1 << 16
INIT_BYTES, MAX_DEPTH, MAX_PLANES = 5, 20, 31
MASK32 = 0xFFFFFFFF


class SymbolModel:
    def __init__(self, nsym: int, nbits: int):
        self.freq, self.total, self.nbits = [1] * nsym, nsym, nbits

    def update(self, s: int) -> None:
        self.freq[s] += SYM_INC
        self.total += SYM_INC
        if self.total > SYM_LIMIT:
            self.freq = [(f + 1) >> 1 for f in self.freq]
            self.total = sum(self.freq)


def _prob_update(probs: list, i: int, bit: int) -> None:
    p = probs[i]
    probs[i] = p - (p >> PROB_SHIFT) if bit else p + (((1 << PROB_BITS) - p) >> PROB_SHIFT)


class Encoder:
    def __init__(self, raw: bool):
        self.out = bytearray()
        self.low, self.range, self.cache, self.cache_size, self.shifts = 0, MASK32, 0, 1, 0
        self.raw, self.bits = raw, []

    def _shift_low(self) -> None:
        if (self.low & MASK32) < 0xFF000000 or (self.low >> 32):
            carry, temp = self.low >> 32, self.cache
            while True:
                self.out.append((temp + carry) & 0xFF)
                temp = 0xFF
                self.cache_size -= 1
                if not self.cache_size:
                    break
            self.cache = (self.low >> 24) & 0xFF
        self.cache_size += 1
        self.shifts += 1
        self.low = (self.low & 0x00FFFFFF) << 8

    def _normalize(self) -> None:
        while self.range < TOP:
            self.range = (self.range << 8) & MASK32
            self._shift_low()

    def _rawbit(self, bit: int) -> None:
        self.bits.append(bit & 1)
        if len(self.bits) == 8:
            self.out.append(int("".join(map(str, self.bits)), 2))
            self.bits = []

    def bit(self, probs: list, i: int, bit: int) -> None:
        if self.raw:
            return self._rawbit(bit)
        bound = (self.range >> PROB_BITS) * probs[i]
        if bit:
            self.low += bound
            self.range -= bound
        else:
            self.range = bound
        _prob_update(probs, i, bit)
        self._normalize()

    def symbol(self, m: SymbolModel, s: int) -> None:
        if self.raw:
            for i in range(m.nbits - 1, -1, -1):
                self._rawbit(s >> i)
            return
        cum = sum(m.freq[:s])
        r = self.range // m.total
        self.low += r * cum
        self.range = r * m.freq[s]
        m.update(s)
        self._normalize()

    def tell(self) -> int:
        return len(self.out) + (len(self.bits) > 0) if self.raw else INIT_BYTES + self.shifts

    def flush(self) -> None:
        if self.raw:
            if self.bits:
                self.out.append(int("".join(map(str, self.bits)), 2) << (8 - len(self.bits)))
            return
        for _ in range(5):
            self._shift_low()


class Decoder:
    def __init__(self, data: bytes, raw: bool):
        self.data, self.pos, self.raw = data, 0, raw
        self.range, self.code, self.overrun, self.ok = MASK32, 0, False, True
        if not raw:
            for _ in range(INIT_BYTES):
                self.code = ((self.code << 8) | self._byte()) & MASK32

    def _byte(self) -> int:
        self.pos += 1
        if self.pos > len(self.data):
            self.overrun = True
            return 0
        return self.data[self.pos - 1]

    def _rawbit(self) -> int:
        byte, self.pos = self.pos >> 3, self.pos + 1
        if byte >= len(self.data):
            self.ok = False
            return 0
        return (self.data[byte] >> (7 - ((self.pos - 1) & 7))) & 1

    def _normalize(self) -> None:
        while self.range < TOP:
            self.range = (self.range << 8) & MASK32
            self.code = ((self.code << 8) | self._byte()) & MASK32

    def bit(self, probs: list, i: int) -> int:
        if self.raw:
            return self._rawbit()
        self.ok = not self.overrun
        bound = (self.range >> PROB_BITS) * probs[i]
        if self.code < bound:
            self.range, bit = bound, 0
        else:
            self.code -= bound
            self.range -= bound
            bit = 1
        _prob_update(probs, i, bit)
        self._normalize()
        return bit

    def symbol(self, m: SymbolModel) -> int:
        if self.raw:
            s = 0
            for _ in range(m.nbits):
                s = (s << 1) | self._rawbit()
            return min(s, len(m.freq) - 1)
        self.ok = not self.overrun
        r = self.range // m.total
        v = min(self.code // r, m.total - 1)
        s = cum = 0
        while cum + m.freq[s] <= v:
            cum += m.freq[s]
            s += 1
        self.code -= r * cum
        self.range = r * m.freq[s]
        m.update(s)
        self._normalize()
        return s

    def tell(self) -> int:
        used = (self.pos + 7) // 8 if self.raw else self.pos
        return min(used, len(self.data))


# --------------------------------------------------------------------------- SPECK
def _split(box):
    """Offspring of ``box = (c, t, y, x, nt, ny, nx)`` in t, y, x order."""
    c, t, y, x, nt, ny, nx = box

    def halves(a, n):
        return [(a, n)] if n == 1 else [(a, (n + 1) // 2), (a + (n + 1) // 2, n // 2)]

    return [
        (c, t0, y0, x0, ct, cy, cx) for t0, ct in halves(t, nt) for y0, cy in halves(y, ny) for x0, cx in halves(x, nx)
    ]


class _Models:
    def __init__(self):
        init = 1 << (PROB_BITS - 1)
        self.sig, self.sigpx, self.sign, self.refine = [init] * MAX_DEPTH, [init] * 4, [init] * 3, [init] * 6
        self.pat = [{k: SymbolModel((1 << k) - 1, k) for k in range(2, 9)} for _ in range(MAX_DEPTH)]


def _sig_context(models, sigmap, box, depth):
    """(model list, index) for ProcessS on ``box``: by depth, or by significant neighbours."""
    c, t, y, x, nt, ny, nx = box
    if nt * ny * nx != 1:
        return models.sig, depth
    _, T, H, W = sigmap.shape
    n = sum(
        int(sigmap[c, tt, yy, xx])
        for tt, yy, xx in ((t, y, x - 1), (t, y, x + 1), (t, y - 1, x), (t, y + 1, x), (t - 1, y, x), (t + 1, y, x))
        if 0 <= tt < T and 0 <= yy < H and 0 <= xx < W
    )
    return models.sigpx, min(n, 3)


def _midpoint(mag: int, n: int, bias: float) -> float:
    return float(mag & ~((1 << n) - 1)) + (0.5 + bias) * 2.0**n


def encode(coef: np.ndarray, max_bytes: int, bias: float = -0.125, raw: bool = False):
    """Same contract as ``geovideo.codec._speck.encode`` for ``coef`` of shape (3, T, H, W)."""
    coef = np.asarray(coef, dtype=np.float32)
    mag = np.abs(coef.astype(np.float64)).astype(np.int64)
    if not np.all(np.abs(coef.astype(np.float64)) < 2.0**31):
        raise ValueError("a coefficient is NaN, infinite or needs more than 31 bit-planes")
    flat_c, flat_m = coef.ravel(), mag.ravel()
    block = coef[0].size
    T, H, W = coef.shape[1:]
    state = {"sqerr": float(np.sum(np.abs(coef.astype(np.float64)) ** 2)), "lsp": []}
    models, enc = _Models(), Encoder(raw)
    limit = max(max_bytes - 1, 0)

    def index(b):
        c, t, y, x = b[:4]
        return c * block + (t * H + y) * W + x

    def bits(b):
        c, t, y, x, nt, ny, nx = b
        return int(mag[c, t : t + nt, y : y + ny, x : x + nx].max()).bit_length()

    def pixel(b, n):
        i = index(b)
        enc.bit(models.sign, b[0], int(np.signbit(flat_c[i])))
        state["lsp"].append(i)
        sigmap.flat[i] = 1
        x, xh = abs(float(flat_c[i])), (1.5 + bias) * 2.0**n
        state["sqerr"] += (x - xh) ** 2 - x * x

    def codes(b, depth, n):
        kids = _split(b)
        kbits = [bits(k) for k in kids]
        pattern = sum(1 << i for i, kb in enumerate(kbits) if kb > n)
        enc.symbol(models.pat[depth][len(kids)], pattern - 1)
        for i, k in enumerate(kids):
            if not (pattern >> i) & 1:
                lis[depth + 1].append((k, kbits[i]))
            elif k[4] * k[5] * k[6] == 1:
                pixel(k, n)
            else:
                codes(k, depth + 1, n)

    lis = [[] for _ in range(MAX_DEPTH)]
    sigmap = np.zeros(coef.shape, np.uint8)
    for c in range(3):
        root = (c, 0, 0, 0, T, H, W)
        lis[0].append((root, bits(root)))
    planes = int(mag.max()).bit_length() if mag.size else 0
    points, full = [], lambda: len(enc.out) >= limit
    cut, older = max_bytes == 0, 0
    for n in range(planes - 1, -1, -1):
        if cut:
            break
        old = len(state["lsp"])
        for d in range(MAX_DEPTH - 1, -1, -1):
            keep = []
            for b, bb in lis[d]:
                if cut or full():
                    cut = True
                    break
                sig = int(bb > n)
                enc.bit(*_sig_context(models, sigmap, b, d), sig)
                if not sig:
                    keep.append((b, bb))
                elif b[4] * b[5] * b[6] == 1:
                    pixel(b, n)
                else:
                    codes(b, d, n)
            if cut:
                break
            lis[d] = keep
        for j, i in enumerate(state["lsp"][:old]):
            if cut or full():
                cut = True
                break
            m = int(flat_m[i])
            enc.bit(models.refine, 2 * (i // block) + (j >= older), (m >> n) & 1)
            x = abs(float(flat_c[i]))
            state["sqerr"] += (x - _midpoint(m, n, bias)) ** 2 - (x - _midpoint(m, n + 1, bias)) ** 2
        if cut:
            break
        older = old
        points.append((1 + enc.tell(), max(state["sqerr"], 0.0)))
    if not cut:
        enc.flush()
    data = (bytes([planes]) + bytes(enc.out))[:max_bytes]
    return data, [p for p in points if p[0] <= len(data)]


def decode(data: bytes, frames: int, height: int, width: int, bias: float = -0.125, raw: bool = False):
    """Returns ``(values (3, T, H, W) float64, bytes_used, planes, planes_complete)``."""
    out = np.zeros((3, frames, height, width))
    flat = out.reshape(-1)
    block = frames * height * width
    if not data:
        return out, 0, 0, 0
    if data[0] > MAX_PLANES:
        raise ValueError("corrupt stream: more than 31 bit-planes")
    planes, dec, models = data[0], Decoder(bytes(data[1:]), raw), _Models()
    lsp, lis = [], [[] for _ in range(MAX_DEPTH)]
    sigmap = np.zeros(out.shape, np.uint8)
    lis[0] = [(c, 0, 0, 0, frames, height, width) for c in range(3)]
    complete, used = 0, 1

    class Stop(Exception):
        pass

    def pixel(b, n):
        c, t, y, x = b[:4]
        i = c * block + (t * height + y) * width + x
        negative = dec.bit(models.sign, c)
        if not dec.ok:
            raise Stop
        v = (1.5 + bias) * 2.0**n
        flat[i] = -v if negative else v
        lsp.append(i)
        sigmap.flat[i] = 1

    def codes(b, depth, n):
        kids = _split(b)
        pattern = dec.symbol(models.pat[depth][len(kids)]) + 1
        if not dec.ok:
            raise Stop
        for i, k in enumerate(kids):
            if not (pattern >> i) & 1:
                lis[depth + 1].append(k)
            elif k[4] * k[5] * k[6] == 1:
                pixel(k, n)
            else:
                codes(k, depth + 1, n)

    older = 0
    try:
        for n in range(planes - 1, -1, -1):
            old = len(lsp)
            for d in range(MAX_DEPTH - 1, -1, -1):
                keep = []
                for b in lis[d]:
                    sig = dec.bit(*_sig_context(models, sigmap, b, d))
                    if not dec.ok:
                        raise Stop
                    if not sig:
                        keep.append(b)
                    elif b[4] * b[5] * b[6] == 1:
                        pixel(b, n)
                    else:
                        codes(b, d, n)
                lis[d] = keep
            for j, i in enumerate(lsp[:old]):
                bit = dec.bit(models.refine, 2 * (i // block) + (j >= older))
                if not dec.ok:
                    raise Stop
                step = (0.5 - bias) * 2.0**n if bit else -(0.5 + bias) * 2.0**n
                flat[i] += -step if flat[i] < 0 else step
            older = old
            complete += 1
            used = 1 + dec.tell()
    except Stop:
        used = 1 + dec.tell()
    return out, used, planes, complete
