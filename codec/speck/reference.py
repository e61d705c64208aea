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
        self.raw = raw
        self.bits: list[int] = []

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
        self.range, self.code, self.overrun = MASK32, 0, False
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
            self.overrun = True
            return 0
        return (self.data[byte] >> (7 - ((self.pos - 1) & 7))) & 1

    def _normalize(self) -> None:
        while self.range < TOP:
            self.range = (self.range << 8) & MASK32
            self.code = ((self.code << 8) | self._byte()) & MASK32

    @property
    def ok(self) -> bool:
        """Whether every decision so far rests on input bytes only (see rangecoder.h)."""
        return not self.overrun

    def bit(self, probs: list, i: int) -> int:
        if self.raw:
            return self._rawbit()
        self._normalize()
        bound = (self.range >> PROB_BITS) * probs[i]
        if self.code < bound:
            self.range, bit = bound, 0
        else:
            self.code -= bound
            self.range -= bound
            bit = 1
        _prob_update(probs, i, bit)
        return bit

    def symbol(self, m: SymbolModel) -> int:
        if self.raw:
            s = 0
            for _ in range(m.nbits):
                s = (s << 1) | self._rawbit()
            return min(s, len(m.freq) - 1)
        self._normalize()
        r = self.range // m.total
        v = min(self.code // r, m.total - 1)
        s = cum = 0
        while cum + m.freq[s] <= v:
            cum += m.freq[s]
            s += 1
        self.code -= r * cum
        self.range = r * m.freq[s]
        m.update(s)
        return s

    def tell(self) -> int:
        used = (self.pos + 7) // 8 if self.raw else self.pos
        return min(used, len(self.data))


# --------------------------------------------------------------------------- SPECK
def _split(box):
    """Offspring of ``box = (c, t, y, x, nt, ny, nx)`` in t, y, x order (x fastest)."""
    c, t, y, x, nt, ny, nx = box

    def halves(a, n):
        return [(a, n)] if n == 1 else [(a, (n + 1) // 2), (a + (n + 1) // 2, n // 2)]

    return [
        (c, t0, y0, x0, ct, cy, cx) for t0, ct in halves(t, nt) for y0, cy in halves(y, ny) for x0, cx in halves(x, nx)
    ]


class _Models:
    def __init__(self):
        init = 1 << (PROB_BITS - 1)
        self.sig, self.sigpx, self.sign, self.refine = [init] * MAX_DEPTH, [init] * 4, [init] * 27, [init] * 6
        self.pat = [{k: SymbolModel((1 << k) - 1, k) for k in range(2, 9)} for _ in range(MAX_DEPTH)]


class _Lists:
    """LIP (single coefficients, as (c, t, y, x)), LIS by depth, LSP, significance map."""

    def __init__(self, shape):
        self.shape = shape
        self.lip, self.lis, self.lsp = [], [[] for _ in range(MAX_DEPTH)], []
        self.sigmap = np.zeros((3, shape[1] + 2, shape[2] + 2, shape[3] + 2), np.uint8)
        for c in range(3):
            self.add((c, 0, 0, 0, *shape[1:]), 0)

    def add(self, box, depth):
        """An insignificant set joins the LIP or the LIS at ``depth``."""
        if box[4] * box[5] * box[6] == 1:
            self.lip.append(box[:4])
        else:
            self.lis[depth].append(box)

    def index(self, px):
        c, t, y, x = px
        _, T, H, W = self.shape
        return ((c * T + t) * H + y) * W + x

    def pixel_context(self, models, px):
        """The ProcessS model of a coefficient: how many of its 6 neighbours are significant."""
        c, t, y, x = px
        m = self.sigmap[c]
        near = (m[t + 1, y + 1, x], m[t + 1, y + 1, x + 2], m[t + 1, y, x + 1], m[t + 1, y + 2, x + 1])
        n = sum(int(v) & 1 for v in (*near, m[t, y + 1, x + 1], m[t + 2, y + 1, x + 1]))
        return models.sigpx, min(n, 3)

    def sign_context(self, models, px):
        """The sign model: coordinate, and the signs (none, +, -) of the x - 1 and y - 1 neighbours."""
        c, t, y, x = px
        left, up = (int(self.sigmap[c, t + 1, y + 1, x]) + 1) >> 1, (int(self.sigmap[c, t + 1, y, x + 1]) + 1) >> 1
        return models.sign, 9 * c + 3 * left + up

    def significant(self, px, negative):
        """The map holds 1 for a positive significant coefficient, 3 for a negative one."""
        self.sigmap[px[0], px[1] + 1, px[2] + 1, px[3] + 1] = 3 if negative else 1
        self.lsp.append(self.index(px))


def _midpoint(mag: int, n: int, bias: float) -> float:
    return float(mag & ~((1 << n) - 1)) + (0.5 + bias) * 2.0**n


def encode(coef: np.ndarray, max_bytes: int, bias: float = -0.0625, raw: bool = False):
    """Same contract as ``geovideo.codec.speck._speck.encode`` for ``coef`` of shape (3, T, H, W)."""
    coef = np.asarray(coef, dtype=np.float32)
    absval = np.abs(coef.astype(np.float64))
    if not np.all(absval < 2.0**31):
        raise ValueError("a coefficient is NaN, infinite or needs more than 31 bit-planes")
    mag = absval.astype(np.int64)
    flat_c, flat_m, block = coef.ravel(), mag.ravel(), coef[0].size
    models, enc, lists = _Models(), Encoder(raw), _Lists(coef.shape)
    sqerr = [float(np.sum(absval**2))]
    blocks = [float(np.sum(a**2)) for a in absval]  # each block's own
    limit = max(max_bytes - 1, 0)

    def bits(b):
        c, t, y, x, nt, ny, nx = b
        return int(mag[c, t : t + nt, y : y + ny, x : x + nx].max()).bit_length()

    def significant(px, n):
        i = lists.index(px)
        negative = int(np.signbit(flat_c[i]))
        enc.bit(*lists.sign_context(models, px), negative)
        lists.significant(px, negative)
        x, xh = abs(float(flat_c[i])), (1.5 + bias) * 2.0**n
        sqerr[0] += (x - xh) ** 2 - x * x
        blocks[i // block] += (x - xh) ** 2 - x * x

    def codes(b, depth, n):
        kids = _split(b)
        kbits = [bits(k) for k in kids]
        pattern = sum(1 << i for i, kb in enumerate(kbits) if kb > n)
        enc.symbol(models.pat[depth][len(kids)], pattern - 1)
        for i, k in enumerate(kids):
            sig = (pattern >> i) & 1
            if k[4] * k[5] * k[6] == 1 and sig:
                significant(k[:4], n)
            elif sig:
                codes(k, depth + 1, n)
            else:
                lists.add(k, depth + 1)

    planes = int(mag.max()).bit_length() if mag.size else 0
    points, older = [], 0

    def run():
        nonlocal older
        for n in range(planes - 1, -1, -1):
            old, keep = len(lists.lsp), []
            for px in lists.lip:
                if len(enc.out) >= limit:
                    return True
                sig = int((int(mag[px]) >> n) != 0)
                enc.bit(*lists.pixel_context(models, px), sig)
                if sig:
                    significant(px, n)
                else:
                    keep.append(px)
            lists.lip = keep
            for d in range(MAX_DEPTH - 1, -1, -1):
                keep = []
                for b in lists.lis[d]:
                    if len(enc.out) >= limit:
                        return True
                    sig = int(bits(b) > n)
                    enc.bit(models.sig, d, sig)
                    if sig:
                        codes(b, d, n)
                    else:
                        keep.append(b)
                lists.lis[d] = keep
            for j, i in enumerate(lists.lsp[:old]):
                if len(enc.out) >= limit:
                    return True
                m = int(flat_m[i])
                enc.bit(models.refine, 2 * (i // block) + (j >= older), (m >> n) & 1)
                x = abs(float(flat_c[i]))
                gain = (x - _midpoint(m, n, bias)) ** 2 - (x - _midpoint(m, n + 1, bias)) ** 2
                sqerr[0] += gain
                blocks[i // block] += gain
            older = old
            points.append((1 + enc.tell(), max(sqerr[0], 0.0), tuple(max(e, 0.0) for e in blocks)))
        return False

    cut = max_bytes == 0 or run()
    if not cut:
        enc.flush()
    data = (bytes([planes]) + bytes(enc.out))[:max_bytes]
    return data, [p for p in points if p[0] <= len(data)]


class _Stop(Exception):
    pass


def decode(data: bytes, frames: int, height: int, width: int, bias: float = -0.0625, raw: bool = False):
    """Returns ``(values (3, T, H, W) float64, bytes_used, planes, planes_complete)``."""
    shape = (3, frames, height, width)
    out = np.zeros(shape)
    flat, block = out.reshape(-1), frames * height * width
    if not data:
        return out, 0, 0, 0
    if data[0] > MAX_PLANES:
        raise ValueError("corrupt stream: more than 31 bit-planes")
    planes, dec, models, lists = data[0], Decoder(bytes(data[1:]), raw), _Models(), _Lists(shape)
    complete, used = 0, 1

    def checked(value):
        if not dec.ok:
            raise _Stop
        return value

    def significant(px, n):
        negative = checked(dec.bit(*lists.sign_context(models, px)))
        v = (1.5 + bias) * 2.0**n
        flat[lists.index(px)] = -v if negative else v
        lists.significant(px, negative)

    def codes(b, depth, n):
        kids = _split(b)
        pattern = checked(dec.symbol(models.pat[depth][len(kids)])) + 1
        for i, k in enumerate(kids):
            sig = (pattern >> i) & 1
            if k[4] * k[5] * k[6] == 1 and sig:
                significant(k[:4], n)
            elif sig:
                codes(k, depth + 1, n)
            else:
                lists.add(k, depth + 1)

    older = 0
    try:
        for n in range(planes - 1, -1, -1):
            old, keep = len(lists.lsp), []
            for px in lists.lip:
                if checked(dec.bit(*lists.pixel_context(models, px))):
                    significant(px, n)
                else:
                    keep.append(px)
            lists.lip = keep
            for d in range(MAX_DEPTH - 1, -1, -1):
                keep = []
                for b in lists.lis[d]:
                    if checked(dec.bit(models.sig, d)):
                        codes(b, d, n)
                    else:
                        keep.append(b)
                lists.lis[d] = keep
            for j, i in enumerate(lists.lsp[:old]):
                bit = checked(dec.bit(models.refine, 2 * (i // block) + (j >= older)))
                step = (0.5 - bias) * 2.0**n if bit else -(0.5 + bias) * 2.0**n
                flat[i] += -step if flat[i] < 0 else step
            older = old
            complete += 1
            used = 1 + dec.tell()
    except _Stop:
        used = 1 + dec.tell()
    return out, used, planes, complete
