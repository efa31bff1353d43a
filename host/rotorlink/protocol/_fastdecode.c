/* The decoders' healthy-frame paths in C (optional: codec.py and batch.py fall
 * back to their pure-Python and numpy paths when this module is not built;
 * `make proto-ext`).
 *
 * method(decoder, data), installed as StreamDecoder.feed, takes a read on the
 * decoder's own state (State, its base class: _pend, _over, _expected,
 * frames_ok, seq_gaps) and builds the typed message of every frame the read
 * completes that is a fixed-size catalogue message of its length with a good
 * CRC: COBS decode, CRC-32 (zlib's), then the message class's tuple filled
 * straight from the bytes by the per-id layout codec.py passes to setup(). It
 * stops at the first frame that is anything else and hands the rest to the
 * Python decoder, which judges that frame (and counts its error) exactly as it
 * would have: this module only ever delivers what the Python path would
 * deliver, with the same counters.
 *
 * scan(), for batch.py's decode_log, does the same for a whole capture in one
 * pass, writing each healthy frame (tail messages too) straight into its
 * message's numpy rows, and leaves every other frame to the numpy passes.
 *
 * Why C: at the reads a serial port or a CAN bus hands over (8 to 64 bytes, one
 * or two frames), a frame costs about ten Python-level calls and a tuple copy
 * (struct.unpack, then the class) and a read a Python frame; here a read is one
 * C call, with no dict lookup, and no allocation but the messages'.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define MAX_COLLECTED 247 /* most bytes collected for one frame (COBS of 246) */
#define MIN_FRAME 6       /* seq, id, CRC */
#define MAX_VALUES 246

typedef struct {
    PyTypeObject *cls;           /* NULL: not a fixed-size catalogue message */
    uint8_t raw_len;             /* decoded frame bytes, seq..CRC */
    uint8_t nvals;               /* values after seq and id */
    char codes[MAX_VALUES];      /* one code per value: B b H h I i Q q f; x skips */
    uint8_t off[MAX_VALUES];     /* where each value starts in the decoded frame */
} layout_t;

static layout_t layouts[256];
static uint32_t crc_init;    /* zlib.crc32 state after the protocol version byte */
static uint32_t crc_residue; /* crc32 of a frame followed by its own CRC */
static int ready;

/* CRC-32 slicing by 8 (8 KiB of tables): a frame's CRC costs a few ns, not a
 * table step per byte */
static uint32_t crc_tables[8][256];

static void make_crc_table(void) {
    for (uint32_t i = 0; i < 256; i++) {
        uint32_t c = i;
        for (int k = 0; k < 8; k++) c = (c & 1u) ? (c >> 1) ^ 0xEDB88320u : c >> 1;
        crc_tables[0][i] = c;
    }
    for (int t = 1; t < 8; t++)
        for (int i = 0; i < 256; i++)
            crc_tables[t][i] =
                (crc_tables[t - 1][i] >> 8) ^ crc_tables[0][crc_tables[t - 1][i] & 0xFFu];
}

/* zlib.crc32(data, init) */
static uint32_t crc32_update(uint32_t init, const uint8_t *p, size_t n) {
    uint32_t c = ~init;
    while (n >= 8) {
        uint32_t lo = c ^ ((uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16)
                           | ((uint32_t)p[3] << 24));
        c = crc_tables[7][lo & 0xFFu] ^ crc_tables[6][(lo >> 8) & 0xFFu]
            ^ crc_tables[5][(lo >> 16) & 0xFFu] ^ crc_tables[4][lo >> 24]
            ^ crc_tables[3][p[4]] ^ crc_tables[2][p[5]] ^ crc_tables[1][p[6]]
            ^ crc_tables[0][p[7]];
        p += 8;
        n -= 8;
    }
    while (n--) c = crc_tables[0][(c ^ *p++) & 0xFFu] ^ (c >> 8);
    return ~c;
}

static int value_size(char code) {
    switch (code) {
    case 'B': case 'b': return 1;
    case 'H': case 'h': return 2;
    case 'I': case 'i': case 'f': return 4;
    case 'Q': case 'q': return 8;
    default: return -1;
    }
}

/* Every int of 8 and 16-bit fields, made once and shared (ints are immutable:
 * CPython shares -5..256 the same way). Most values a board sends are 16-bit
 * (accel, gyro, temperature, pulse widths, millivolts), so a decoded message
 * costs one allocation, not one per value. At most 98304 objects (about 3 MiB)
 * if a stream held every value; the table itself is 768 KiB of zeroed pointers,
 * paged in as values are seen. Index: value + 32768 (int16 -32768 .. uint16 65535). */
#define INT_CACHE_MIN (-32768)
#define INT_CACHE_MAX 65535
static PyObject *int_cache[INT_CACHE_MAX - INT_CACHE_MIN + 1];

static PyObject *cached_int(long v) {
    PyObject **slot = &int_cache[v - INT_CACHE_MIN];
    PyObject *o = *slot;
    if (!o) {
        if (!(o = PyLong_FromLong(v))) return NULL;
        *slot = o;    /* the table's own reference, for the life of the process */
    }
    Py_INCREF(o);
    return o;
}

/* One Python value of the given code at p (little-endian). */
static PyObject *value_at(char code, const uint8_t *p) {
    switch (code) {
    case 'B': return cached_int(p[0]);
    case 'b': return cached_int((int8_t)p[0]);
    case 'H': return cached_int((long)(p[0] | (p[1] << 8)));
    case 'h': return cached_int((int16_t)(uint16_t)(p[0] | (p[1] << 8)));
    case 'I': case 'i': case 'f': {
        uint32_t u = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16)
                     | ((uint32_t)p[3] << 24);
        if (code == 'I') return PyLong_FromUnsignedLong(u);
        if (code == 'i') return PyLong_FromLong((int32_t)u);
        float f;
        memcpy(&f, &u, sizeof f);
        return PyFloat_FromDouble((double)f);
    }
    case 'Q': case 'q': {
        uint64_t u = 0;
        for (int k = 7; k >= 0; k--) u = (u << 8) | p[k];
        if (code == 'Q') return PyLong_FromUnsignedLongLong(u);
        return PyLong_FromLongLong((int64_t)u);
    }
    default:
        PyErr_SetString(PyExc_SystemError, "_fastdecode: bad layout code");
        return NULL;
    }
}

/* setup(crc_init, crc_residue, entries): entries is a sequence of
 * (msg_id, cls, raw_len, fmt) with fmt the struct format of the payload
 * (little-endian codes with repeat counts, as MessageSpec.payload_struct has). */
static PyObject *fd_setup(PyObject *self, PyObject *args) {
    (void)self;
    unsigned long init, residue;
    PyObject *entries;
    if (!PyArg_ParseTuple(args, "kkO", &init, &residue, &entries)) return NULL;
    PyObject *seq = PySequence_Fast(entries, "_fastdecode.setup: entries must be a sequence");
    if (!seq) return NULL;
    for (int i = 0; i < 256; i++) Py_CLEAR(layouts[i].cls);
    memset(layouts, 0, sizeof layouts);
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    for (Py_ssize_t i = 0; i < n; i++) {
        int mid, raw_len;
        PyObject *cls;
        const char *fmt;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(seq, i), "iO!is", &mid, &PyType_Type,
                              &cls, &raw_len, &fmt))
            goto fail;
        if (mid < 0 || mid > 255 || raw_len < MIN_FRAME || raw_len > MAX_COLLECTED - 1
            || !PyType_IsSubtype((PyTypeObject *)cls, &PyTuple_Type)) {
            PyErr_SetString(PyExc_ValueError, "_fastdecode.setup: bad entry");
            goto fail;
        }
        layout_t *lay = &layouts[mid];
        int size = 2, count = 0;
        for (const char *c = fmt; *c; c++) {
            if (*c == '<') continue;
            int rep = 0;
            while (*c >= '0' && *c <= '9') rep = rep * 10 + (*c++ - '0');
            if (!*c) break;
            if (rep == 0) rep = 1;
            if (*c == 'x') {
                size += rep;
                continue;
            }
            int vs = value_size(*c);
            if (vs < 0 || count + rep > MAX_VALUES) {
                PyErr_Format(PyExc_ValueError, "_fastdecode.setup: format %s", fmt);
                goto fail;
            }
            for (int k = 0; k < rep; k++) {
                if (size + vs > MAX_COLLECTED - 1 - 4) {
                    PyErr_Format(PyExc_ValueError, "_fastdecode.setup: format %s", fmt);
                    goto fail;
                }
                lay->codes[count] = *c;
                lay->off[count] = (uint8_t)size;
                count++;
                size += vs;
            }
        }
        if (size + 4 != raw_len) {
            PyErr_Format(PyExc_ValueError, "_fastdecode.setup: id %d: format %s is %d bytes, "
                         "frame %d", mid, fmt, size + 4, raw_len);
            goto fail;
        }
        Py_INCREF(cls);
        lay->cls = (PyTypeObject *)cls;
        lay->raw_len = (uint8_t)raw_len;
        lay->nvals = (uint8_t)count;
    }
    Py_DECREF(seq);
    make_crc_table();
    crc_init = (uint32_t)init;
    crc_residue = (uint32_t)residue;
    ready = 1;
    Py_RETURN_NONE;
fail:
    Py_DECREF(seq);
    for (int i = 0; i < 256; i++) Py_CLEAR(layouts[i].cls);
    ready = 0;
    return NULL;
}

/* The message of one decoded frame, or NULL (an exception set) */
static PyObject *build(const layout_t *lay, const uint8_t *raw) {
    /* Allocated untracked and not zeroed (PyType_GenericAlloc would clear it and
     * hand it to the collector, which has nothing to find in ints and floats):
     * every item is set below before anything can fail. */
    Py_ssize_t n = 2 + lay->nvals;
    PyTupleObject *t = PyObject_GC_NewVar(PyTupleObject, lay->cls, n);
    if (!t) return NULL;
    PyObject **item = t->ob_item;
    for (Py_ssize_t j = 0; j < n; j++) {
        PyObject *v = j < 2 ? cached_int(raw[j])   /* seq and id */
                            : value_at(lay->codes[j - 2], raw + lay->off[j - 2]);
        if (!v) {
            for (; j < n; j++) item[j] = NULL;
            Py_DECREF(t);
            return NULL;
        }
        item[j] = v;
    }
    return (PyObject *)t;
}

/* The decoder's own state (StreamDecoder's base class where this module is built):
 * the frame in progress, whether an oversized one is being discarded, the next
 * expected sequence number and the two counters this module moves. Held in C so
 * that a read costs no dict lookup and no bytes object for the frame in
 * progress; the Python paths read and write the same fields as attributes
 * (_pend, _over, _expected, frames_ok, seq_gaps), with the same values the
 * pure-Python decoder keeps in its instance dict. */
typedef struct {
    PyObject_HEAD
    Py_ssize_t pend_len;
    Py_ssize_t frames_ok;
    Py_ssize_t seq_gaps;
    int over;      /* discarding an oversized frame up to the next 0x00 */
    int expected;  /* -1 until the first valid frame, then 0..255 */
    uint8_t pend[MAX_COLLECTED];
} state_t;

static PyTypeObject state_type;

static PyObject *state_new(PyTypeObject *type, PyObject *args, PyObject *kwds) {
    (void)args;
    (void)kwds;
    state_t *s = (state_t *)type->tp_alloc(type, 0);
    if (s) s->expected = -1;
    return (PyObject *)s;
}

static int no_delete(PyObject *value, const char *name) {
    if (value) return 0;
    PyErr_Format(PyExc_AttributeError, "cannot delete the decoder's %s", name);
    return -1;
}

static PyObject *get_pend(PyObject *self, void *closure) {
    (void)closure;
    state_t *s = (state_t *)self;
    return PyBytes_FromStringAndSize((const char *)s->pend, s->pend_len);
}

static int set_pend(PyObject *self, PyObject *value, void *closure) {
    (void)closure;
    if (no_delete(value, "_pend") < 0) return -1;
    state_t *s = (state_t *)self;
    if (!PyBytes_Check(value)) {
        PyErr_SetString(PyExc_TypeError, "the frame in progress (_pend) must be bytes");
        return -1;
    }
    Py_ssize_t n = PyBytes_GET_SIZE(value);
    if (n > MAX_COLLECTED) {
        PyErr_Format(PyExc_ValueError, "the frame in progress (_pend) holds at most %d "
                     "bytes, not %zd", MAX_COLLECTED, n);
        return -1;
    }
    memcpy(s->pend, PyBytes_AS_STRING(value), (size_t)n);
    s->pend_len = n;
    return 0;
}

static PyObject *get_over(PyObject *self, void *closure) {
    (void)closure;
    return PyBool_FromLong(((state_t *)self)->over);
}

static int set_over(PyObject *self, PyObject *value, void *closure) {
    (void)closure;
    if (no_delete(value, "_over") < 0) return -1;
    int t = PyObject_IsTrue(value);
    if (t < 0) return -1;
    ((state_t *)self)->over = t;
    return 0;
}

static PyObject *get_expected(PyObject *self, void *closure) {
    (void)closure;
    return PyLong_FromLong(((state_t *)self)->expected);
}

static int set_expected(PyObject *self, PyObject *value, void *closure) {
    (void)closure;
    if (no_delete(value, "_expected") < 0) return -1;
    if (!PyLong_Check(value)) {
        PyErr_SetString(PyExc_TypeError, "the expected sequence number must be an int");
        return -1;
    }
    long v = PyLong_AsLong(value);
    if (v == -1 && PyErr_Occurred()) return -1;
    if (v < -1 || v > 255) {
        PyErr_Format(PyExc_ValueError, "the expected sequence number is -1 or 0..255, "
                     "not %ld", v);
        return -1;
    }
    ((state_t *)self)->expected = (int)v;
    return 0;
}

/* frames_ok and seq_gaps: closure is the field's offset */
static PyObject *get_count(PyObject *self, void *closure) {
    return PyLong_FromSsize_t(*(Py_ssize_t *)(void *)((char *)self + (size_t)closure));
}

static int set_count(PyObject *self, PyObject *value, void *closure) {
    if (no_delete(value, "counter") < 0) return -1;
    if (!PyLong_Check(value)) {
        PyErr_SetString(PyExc_TypeError, "a decoder counter must be an int");
        return -1;
    }
    Py_ssize_t v = PyLong_AsSsize_t(value);
    if (v == -1 && PyErr_Occurred()) return -1;
    *(Py_ssize_t *)(void *)((char *)self + (size_t)closure) = v;
    return 0;
}

static PyGetSetDef state_getset[] = {
    {"_pend", get_pend, set_pend, "the frame in progress (at most 247 bytes)", NULL},
    {"_over", get_over, set_over, "discarding an oversized frame", NULL},
    {"_expected", get_expected, set_expected, "the next expected seq, -1 before the first",
     NULL},
    {"frames_ok", get_count, set_count, "frames delivered as messages",
     (void *)offsetof(state_t, frames_ok)},
    {"seq_gaps", get_count, set_count, "frames missed by sequence number",
     (void *)offsetof(state_t, seq_gaps)},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject state_type = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "rotorlink.protocol._fastdecode.State",
    .tp_basicsize = sizeof(state_t),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "The streaming decoder's state in C (StreamDecoder's base class).",
    .tp_getset = state_getset,
    .tp_new = state_new,
};

/* Messages of one read, gathered on the stack (a read completes a few frames)
 * and made a list of the exact size at the end. */
typedef struct {
    PyObject *list;          /* NULL until more than fit on the stack */
    Py_ssize_t n;
    PyObject *items[32];
} gather_t;

static int gather_add(gather_t *g, PyObject *m) {
    if (g->n == (Py_ssize_t)(sizeof g->items / sizeof g->items[0])) {
        if (!g->list && !(g->list = PyList_New(0))) goto fail;
        for (Py_ssize_t i = 0; i < g->n; i++) {
            if (PyList_Append(g->list, g->items[i]) < 0) goto fail;
            Py_CLEAR(g->items[i]);
        }
        g->n = 0;
    }
    g->items[g->n++] = m;
    return 0;
fail:
    Py_DECREF(m);
    return -1;
}

static void gather_clear(gather_t *g) {
    for (Py_ssize_t i = 0; i < g->n; i++) Py_CLEAR(g->items[i]);
    g->n = 0;
    Py_CLEAR(g->list);
}

/* The list of everything gathered (g is left empty), or NULL */
static PyObject *gather_list(gather_t *g) {
    PyObject *out;
    if (!g->list) {
        out = PyList_New(g->n);
        if (!out) {
            gather_clear(g);
            return NULL;
        }
        for (Py_ssize_t i = 0; i < g->n; i++) PyList_SET_ITEM(out, i, g->items[i]);
        g->n = 0;
        return out;
    }
    for (Py_ssize_t i = 0; i < g->n; i++) {
        if (PyList_Append(g->list, g->items[i]) < 0) {
            gather_clear(g);
            return NULL;
        }
        Py_CLEAR(g->items[i]);
    }
    g->n = 0;
    out = g->list;
    g->list = NULL;
    return out;
}

/* memcpy for the few dozen bytes of a frame: 8 at a time (fixed-size copies are
 * plain moves), where a variable-size memcpy may become a string instruction
 * whose start-up costs more than such a copy. */
static void copy_short(uint8_t *dst, const uint8_t *src, Py_ssize_t n) {
    Py_ssize_t i = 0;
    for (; i + 8 <= n; i += 8) memcpy(dst + i, src + i, 8);
    for (; i < n; i++) dst[i] = src[i];
}

/* COBS-decode a frame of L encoded bytes (1 <= L <= MAX_COLLECTED + 1, no 0x00
 * among them) into row as L-1 bytes: 1 if they are valid COBS, else 0 (row then
 * undefined). Code c is followed by c-1 data bytes, then a 0x00 unless its block
 * ends the frame; a block of code 0xFF (no 0x00 after it) needs 254 data bytes,
 * more than such a frame holds, so every valid frame decodes to exactly L-1
 * bytes, each at its input position minus one, and the decoder only has to
 * follow the chain of codes and zero where each one was: one copy and a step
 * per block, not per byte. The same verdict as the block-by-block decoders
 * (the streaming decoder's cobs.decode, batch._cobs_crc_block). */
static int cobs_row(const uint8_t *f, Py_ssize_t L, uint8_t *row) {
    copy_short(row, f + 1, L - 1);
    Py_ssize_t c = 0;
    for (;;) {
        unsigned code = f[c];
        if (code == 0) return 0;
        c += code;
        if (c >= L) return c == L;
        row[c - 1] = 0;
    }
}

/* The message of one frame of n encoded bytes if it is a healthy fixed-size
 * frame (a new reference, *m); *m NULL if it is any other frame; -1 on error. */
static int healthy(const uint8_t *p, Py_ssize_t n, PyObject **m, int *seq) {
    uint8_t raw[MAX_COLLECTED];
    *m = NULL;
    if (n < MIN_FRAME + 1 || n > MAX_COLLECTED) return 0;
    if (!cobs_row(p, n, raw)) return 0;
    Py_ssize_t r = n - 1;
    const layout_t *lay = &layouts[raw[1]];
    if (!lay->cls || r != lay->raw_len
        || crc32_update(crc_init, raw, (size_t)r) != crc_residue)
        return 0;
    if (!(*m = build(lay, raw))) return -1;
    *seq = raw[0];
    return 0;
}

/* feed(decoder, data) -> list | (list, rest) | None
 *
 * The StreamDecoder's fast path for one read of bytes, on the decoder's state:
 * - None: nothing was changed and the Python path must take the read (the
 *   sequence is not known yet, or an oversized frame is being discarded and
 *   the read ends it);
 * - a list: every frame the read completes was a healthy fixed-size frame, all
 *   delivered, and the frame in progress is kept (cut to 247 bytes, with the
 *   decoder then discarding, if it outgrows them: what the Python path does);
 * - (list, rest): the frames before rest were delivered (state updated, the
 *   frame in progress emptied); rest starts with a frame that the Python path
 *   must judge, or is a frame in progress longer than any frame. */
static PyObject *feed_state(state_t *st, PyObject *data) {
    Py_ssize_t dn = PyBytes_GET_SIZE(data);
    const uint8_t *dp = (const uint8_t *)PyBytes_AS_STRING(data);
    const uint8_t *z = memchr(dp, 0, (size_t)dn);
    if (st->over) {
        if (z) Py_RETURN_NONE;
        return PyList_New(0);    /* still discarding: nothing to keep */
    }
    Py_ssize_t pn = st->pend_len;
    if (!z) {
        Py_ssize_t keep = dn;
        if (pn + dn > MAX_COLLECTED) {
            st->over = 1;
            keep = MAX_COLLECTED - pn;
        }
        memcpy(st->pend + pn, dp, (size_t)keep);
        st->pend_len = pn + keep;
        return PyList_New(0);
    }
    if (st->expected < 0) Py_RETURN_NONE;
    gather_t g;
    g.list = NULL;
    g.n = 0;
    long gaps = 0, frames = 0;
    int exp = st->expected, seq = 0;
    PyObject *m;
    /* the first frame: the one in progress and the read up to its first 0x00 */
    Py_ssize_t first = z - dp, pos = 0;     /* pos: where the next frame starts in data */
    int stopped = 1;
    if (pn + first <= MAX_COLLECTED) {
        uint8_t frame[MAX_COLLECTED];
        const uint8_t *f = dp;
        if (pn) {
            memcpy(frame, st->pend, (size_t)pn);
            memcpy(frame + pn, dp, (size_t)first);
            f = frame;
        }
        if (healthy(f, pn + first, &m, &seq) < 0) goto error;
        if (m) {
            if (gather_add(&g, m) < 0) goto error;
            gaps += (seq - exp) & 0xFF;
            exp = (seq + 1) & 0xFF;
            frames++;
            pos = first + 1;
            stopped = 0;
        }
    }
    if (!stopped) {
        for (;;) {
            const uint8_t *q = memchr(dp + pos, 0, (size_t)(dn - pos));
            if (!q) break;
            Py_ssize_t end = q - dp;
            if (healthy(dp + pos, end - pos, &m, &seq) < 0) goto error;
            if (!m) {
                stopped = 1;
                break;
            }
            if (gather_add(&g, m) < 0) goto error;
            gaps += (seq - exp) & 0xFF;
            exp = (seq + 1) & 0xFF;
            frames++;
            pos = end + 1;
        }
        if (!stopped && dn - pos > MAX_COLLECTED) stopped = 1;  /* Python sets _over */
    }
    PyObject *rest = NULL;
    if (stopped) {
        if (frames == 0 && pn) {    /* rest is the frame in progress and the whole read */
            rest = PyBytes_FromStringAndSize(NULL, pn + dn);
            if (!rest) goto error;
            memcpy(PyBytes_AS_STRING(rest), st->pend, (size_t)pn);
            memcpy(PyBytes_AS_STRING(rest) + pn, dp, (size_t)dn);
        } else if (pos == 0) {
            rest = data;
            Py_INCREF(rest);
        } else {
            rest = PyBytes_FromStringAndSize((const char *)dp + pos, dn - pos);
            if (!rest) goto error;
        }
        st->pend_len = 0;
    } else {
        memcpy(st->pend, dp + pos, (size_t)(dn - pos));
        st->pend_len = dn - pos;
    }
    if (frames) {
        st->expected = exp;
        st->frames_ok += frames;
        st->seq_gaps += gaps;
    }
    PyObject *out = gather_list(&g);
    if (!out) {
        Py_XDECREF(rest);
        return NULL;
    }
    if (!stopped) return out;
    return Py_BuildValue("(NN)", out, rest);
error:
    gather_clear(&g);
    return NULL;
}

static PyObject *fd_feed(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 2 || !PyObject_TypeCheck(args[0], &state_type)
        || !PyBytes_CheckExact(args[1])) {
        PyErr_SetString(PyExc_TypeError, "_fastdecode.feed(decoder, bytes): the decoder "
                        "must be a StreamDecoder built on _fastdecode.State");
        return NULL;
    }
    if (!ready) {
        PyErr_SetString(PyExc_RuntimeError, "_fastdecode.feed before setup");
        return NULL;
    }
    return feed_state((state_t *)args[0], args[1]);
}

static PyObject *s_feed_py, *s_resume;

/* StreamDecoder.feed where this module is built (codec.py installs it as an
 * instance method, so a read costs no Python frame): the reads fd_feed takes,
 * the rest through the decoder's Python methods, _feed_py (any read fd_feed
 * does not take, state unchanged) and _resume (the frames from one fd_feed
 * stopped at). */
static PyObject *fd_method(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "StreamDecoder.feed() takes one argument (data)");
        return NULL;
    }
    PyObject *dec = args[0], *data = args[1];
    if (!PyBytes_CheckExact(data)) return PyObject_CallMethodOneArg(dec, s_feed_py, data);
    PyObject *r = fd_feed(self, args, 2);
    if (!r || PyList_CheckExact(r)) return r;
    if (r == Py_None) {
        Py_DECREF(r);
        return PyObject_CallMethodOneArg(dec, s_feed_py, data);
    }
    PyObject *got = PyTuple_GET_ITEM(r, 0);
    Py_INCREF(got);
    PyObject *more = PyObject_CallMethodOneArg(dec, s_resume, PyTuple_GET_ITEM(r, 1));
    Py_DECREF(r);
    if (!more || PyList_SetSlice(got, PY_SSIZE_T_MAX, PY_SSIZE_T_MAX, more) < 0) {
        Py_XDECREF(more);
        Py_DECREF(got);
        return NULL;
    }
    Py_DECREF(more);
    return got;
}

static PyMethodDef method_def = {
    "feed", (PyCFunction)(void (*)(void))fd_method, METH_FASTCALL,
    "feed(data): decode data; return the messages and errors of every frame it completes."};

/* cobs_rows(buf, starts, L) -> (dec, ok, crc), for batch.py: the k frames of L
 * encoded bytes at starts (int64) in buf, COBS-decoded into k rows of L-1 bytes
 * (dec), whether each is valid COBS (ok, 0 or 1: its last block ends exactly at
 * its end), and zlib.crc32(row, crc_init) of each (crc, uint32, meaningful where
 * ok). The same outcome as batch._cobs_crc_block, frame by frame. */
static PyObject *fd_cobs_rows(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer b, sb;
    Py_ssize_t L;
    if (!PyArg_ParseTuple(args, "y*y*n", &b, &sb, &L)) return NULL;
    PyObject *dec = NULL, *ok = NULL, *crc = NULL;
    if (!ready || L < 1 || L > MAX_COLLECTED || sb.len % 8) {
        PyErr_SetString(PyExc_ValueError, "_fastdecode.cobs_rows: bad arguments");
        goto done;
    }
    Py_ssize_t k = sb.len / 8, n = L - 1;
    const int64_t *starts = sb.buf;
    const uint8_t *p = b.buf;
    dec = PyBytes_FromStringAndSize(NULL, k * n);
    ok = PyBytes_FromStringAndSize(NULL, k);
    crc = PyBytes_FromStringAndSize(NULL, k * 4);
    if (!dec || !ok || !crc) goto done;
    uint8_t *dp = (uint8_t *)PyBytes_AS_STRING(dec), *okp = (uint8_t *)PyBytes_AS_STRING(ok);
    uint32_t *cp = (uint32_t *)(void *)PyBytes_AS_STRING(crc);
    for (Py_ssize_t j = 0; j < k; j++) {
        int64_t s0 = starts[j];
        if (s0 < 0 || s0 + L > b.len) {
            PyErr_SetString(PyExc_ValueError, "_fastdecode.cobs_rows: start out of range");
            goto done;
        }
        const uint8_t *f = p + s0;
        uint8_t *row = dp + j * n;
        int valid = cobs_row(f, L, row);
        if (!valid) memset(row, 0, (size_t)n);
        okp[j] = (uint8_t)valid;
        cp[j] = valid ? crc32_update(crc_init, row, (size_t)n) : 0;
    }
    PyBuffer_Release(&b);
    PyBuffer_Release(&sb);
    return Py_BuildValue("(NNN)", dec, ok, crc);
done:
    Py_XDECREF(dec);
    Py_XDECREF(ok);
    Py_XDECREF(crc);
    PyBuffer_Release(&b);
    PyBuffer_Release(&sb);
    return NULL;
}

/* ---- batch decode (batch.py's decode_log): one pass over a whole capture ---- */

/* scan_plan columns, one row of int32 per message id (batch._scan_plan) */
enum { P_KNOWN, P_WANT, P_ITEMSIZE, P_PAY, P_FIXED, P_TAIL, P_TAILLEN, P_THOST, P_COLS };

/* A growing bytearray (rows of one message, or the frames left to batch.py) */
typedef struct {
    PyObject *ba;
    Py_ssize_t len, cap;
} grow_t;

static uint8_t *grow(grow_t *g, Py_ssize_t add) {
    if (g->len + add > g->cap) {
        Py_ssize_t cap = g->cap ? g->cap : 4096;
        while (cap < g->len + add) cap *= 2;
        if (!g->ba) {
            if (!(g->ba = PyByteArray_FromStringAndSize(NULL, cap))) return NULL;
        } else if (PyByteArray_Resize(g->ba, cap) < 0) {
            return NULL;
        }
        g->cap = cap;
    }
    uint8_t *p = (uint8_t *)PyByteArray_AS_STRING(g->ba) + g->len;
    g->len += add;
    return p;
}

/* the bytearray cut to its length (a new reference; an empty one if none) */
static PyObject *grown(grow_t *g) {
    if (!g->ba) return PyByteArray_FromStringAndSize(NULL, 0);
    if (PyByteArray_Resize(g->ba, g->len) < 0) return NULL;
    PyObject *r = g->ba;
    g->ba = NULL;
    return r;
}

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
/* little-endian host: the file's and the rows' integers are plain loads and stores */
static void put_i64(uint8_t *p, int64_t v) {
    memcpy(p, &v, 8);
}

static uint64_t get_u64(const uint8_t *p) {
    uint64_t u;
    memcpy(&u, p, 8);
    return u;
}

static uint32_t get_u32(const uint8_t *p) {
    uint32_t u;
    memcpy(&u, p, 4);
    return u;
}
#else
static void put_i64(uint8_t *p, int64_t v) {
    uint64_t u = (uint64_t)v;
    for (int k = 0; k < 8; k++) p[k] = (uint8_t)(u >> (8 * k));
}

static uint64_t get_u64(const uint8_t *p) {
    uint64_t u = 0;
    for (int k = 7; k >= 0; k--) u = (u << 8) | p[k];
    return u;
}

static uint32_t get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16)
           | ((uint32_t)p[3] << 24);
}
#endif

typedef struct {
    const int32_t (*plan)[P_COLS];
    int host_time;
    grow_t rows[256];
    grow_t other, other_off, other_t;
    Py_ssize_t frames_ok, seq_gaps;
    int last_seq;     /* -1 before the first frame with a good CRC */
} scan_t;

/* One frame: L encoded bytes at f (at most 248 of them held when L is longer),
 * starting at stream offset off, its delimiter received at t. */
static int scan_frame(scan_t *s, const uint8_t *f, Py_ssize_t L, int64_t off, int64_t t) {
    uint8_t raw[MAX_COLLECTED];
    if (L <= MAX_COLLECTED && L - 1 >= MIN_FRAME && cobs_row(f, L, raw)
        && crc32_update(crc_init, raw, (size_t)(L - 1)) == crc_residue) {
        Py_ssize_t n = L - 1;
        int seq = raw[0];
        if (s->last_seq >= 0) s->seq_gaps += (seq - s->last_seq - 1) & 0xFF;
        s->last_seq = seq;
        const int32_t *p = s->plan[raw[1]];
        Py_ssize_t lo = p[P_FIXED] + MIN_FRAME;
        if (p[P_KNOWN] && n >= lo && n <= lo + p[P_TAIL]) {
            s->frames_ok++;
            if (!p[P_WANT]) return 0;
            uint8_t *row = grow(&s->rows[raw[1]], p[P_ITEMSIZE]);
            if (!row) return -1;
            memset(row, 0, (size_t)p[P_ITEMSIZE]);
            put_i64(row, off);
            row[8] = (uint8_t)seq;
            if (p[P_THOST] >= 0) put_i64(row + p[P_THOST], t);
            copy_short(row + p[P_PAY], raw + 2, n - 6);   /* payload and tail */
            if (p[P_TAIL]) row[p[P_TAILLEN]] = (uint8_t)(n - lo);
            return 0;
        }
    }
    /* anything else is batch.py's to judge: its bytes (an oversized run cut to
     * 248, which is all its verdict needs), where it was and when */
    Py_ssize_t keep = L > MAX_COLLECTED + 1 ? MAX_COLLECTED + 1 : L;
    uint8_t *o = grow(&s->other, keep + 1);
    uint8_t *oo = o ? grow(&s->other_off, 8) : NULL;
    uint8_t *ot = oo ? grow(&s->other_t, 8) : NULL;
    if (!ot) return -1;
    memcpy(o, f, (size_t)keep);
    o[keep] = 0;
    put_i64(oo, off);
    put_i64(ot, t);
    return 0;
}

/* scan(buf, segments, plan, host_time) -> (rows, other, other_off, other_t,
 *                                          frames_ok, seq_gaps, pending)
 *
 * The capture is the concatenation of the segments of buf, each four int64
 * (data offset, data length, index offset, records): a log's blocks (a record
 * index of 12-byte entries, u64 receive time and u32 length, at the index
 * offset), or one segment of raw bytes with no records. Every frame that is a
 * message (good COBS, CRC, a known id of its length, a tail within its room)
 * becomes a row of its message's dtype, laid out as plan says (batch.py builds
 * plan from message_dtype): rows maps id to a bytearray of them. Every other
 * non-empty frame is left to batch.py: its bytes, each followed by a 0x00, in
 * other, with its stream offset (other_off) and receive time (other_t, int64).
 * seq_gaps counts over every frame with a good CRC, in stream order. */
static PyObject *fd_scan(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer b, sg, pl;
    int host_time;
    if (!PyArg_ParseTuple(args, "y*y*y*p", &b, &sg, &pl, &host_time)) return NULL;
    PyObject *result = NULL, *rows = NULL;
    scan_t *s = PyMem_Calloc(1, sizeof *s);
    if (!s) {
        PyErr_NoMemory();
        goto done;
    }
    if (!ready || sg.len % 32 || pl.len != 256 * P_COLS * 4) {
        PyErr_SetString(PyExc_ValueError, "_fastdecode.scan: bad arguments");
        goto done;
    }
    s->plan = (const int32_t (*)[P_COLS])pl.buf;
    s->host_time = host_time;
    s->last_seq = -1;
    for (int i = 0; i < 256; i++) {
        const int32_t *p = s->plan[i];
        if (p[P_KNOWN] && (p[P_ITEMSIZE] < 9 || p[P_FIXED] < 0 || p[P_TAIL] < 0
                           || p[P_PAY] < 9 || p[P_PAY] + p[P_FIXED] + p[P_TAIL] > p[P_ITEMSIZE]
                           || p[P_FIXED] + p[P_TAIL] + MIN_FRAME > MAX_COLLECTED - 1
                           || (p[P_TAIL] && (p[P_TAILLEN] < 9
                                             || p[P_TAILLEN] >= p[P_ITEMSIZE]))
                           || (host_time ? p[P_THOST] < 9 || p[P_THOST] + 8 > p[P_ITEMSIZE]
                                         : p[P_THOST] >= 0))) {
            PyErr_Format(PyExc_ValueError, "_fastdecode.scan: bad plan for id %d", i);
            goto done;
        }
    }
    const uint8_t *buf = b.buf;
    const int64_t *seg = sg.buf;
    Py_ssize_t nseg = sg.len / 32;
    uint8_t carry[MAX_COLLECTED + 1];   /* a frame cut by a segment's end */
    Py_ssize_t carry_len = 0;           /* its length so far (more than it holds) */
    int64_t carry_off = 0, stream = 0;
    for (Py_ssize_t j = 0; j < nseg; j++) {
        int64_t d0 = seg[4 * j], dn = seg[4 * j + 1], i0 = seg[4 * j + 2], k = seg[4 * j + 3];
        if (d0 < 0 || dn < 0 || d0 > b.len - dn
            || (host_time && (k < 1 || i0 < 0 || k > (b.len - i0) / 12))) {
            PyErr_SetString(PyExc_ValueError, "_fastdecode.scan: segment out of range");
            goto done;
        }
        const uint8_t *d = buf + d0;
        const uint8_t *rec = host_time ? buf + i0 : NULL;
        int64_t r = 0, rec_end = 0, t = 0;   /* the record holding the next 0x00 */
        if (rec) {
            rec_end = get_u32(rec + 8);
            t = (int64_t)get_u64(rec);
        }
        Py_ssize_t pos = 0;
        for (;;) {
            const uint8_t *q = memchr(d + pos, 0, (size_t)(dn - pos));
            if (!q) break;
            Py_ssize_t z = q - d;
            if (rec && rec_end <= z) {
                do {
                    if (++r >= k) {
                        PyErr_SetString(PyExc_ValueError,
                                        "_fastdecode.scan: records do not cover a block");
                        goto done;
                    }
                    rec_end += get_u32(rec + 12 * r + 8);
                } while (rec_end <= z);
                t = (int64_t)get_u64(rec + 12 * r);
            }
            int rc;
            if (carry_len) {
                Py_ssize_t room = (Py_ssize_t)sizeof carry - carry_len, add = z - pos;
                if (room > 0) memcpy(carry + carry_len, d + pos, (size_t)(add < room ? add : room));
                carry_len += add;
                rc = carry_len ? scan_frame(s, carry, carry_len, carry_off, t) : 0;
                carry_len = 0;
            } else {
                rc = z > pos ? scan_frame(s, d + pos, z - pos, stream + pos, t) : 0;
            }
            if (rc < 0) goto done;
            pos = z + 1;
        }
        if (pos < dn) {          /* the frame goes on in the next segment */
            if (!carry_len) carry_off = stream + pos;
            Py_ssize_t room = (Py_ssize_t)sizeof carry - carry_len, add = dn - pos;
            if (room > 0) memcpy(carry + carry_len, d + pos, (size_t)(add < room ? add : room));
            carry_len += add;
        }
        stream += dn;
    }
    if (!(rows = PyDict_New())) goto done;
    for (int i = 0; i < 256; i++) {
        if (!s->rows[i].ba) continue;
        PyObject *key = PyLong_FromLong(i), *val = grown(&s->rows[i]);
        int rc = key && val ? PyDict_SetItem(rows, key, val) : -1;
        Py_XDECREF(key);
        Py_XDECREF(val);
        if (rc < 0) goto done;
    }
    PyObject *o = grown(&s->other), *oo = o ? grown(&s->other_off) : NULL;
    PyObject *ot = oo ? grown(&s->other_t) : NULL;
    if (ot)
        result = Py_BuildValue("(OOOOnnn)", rows, o, oo, ot, s->frames_ok, s->seq_gaps,
                               carry_len);
    Py_XDECREF(o);
    Py_XDECREF(oo);
    Py_XDECREF(ot);
done:
    Py_XDECREF(rows);
    if (s) {
        for (int i = 0; i < 256; i++) Py_XDECREF(s->rows[i].ba);
        Py_XDECREF(s->other.ba);
        Py_XDECREF(s->other_off.ba);
        Py_XDECREF(s->other_t.ba);
        PyMem_Free(s);
    }
    PyBuffer_Release(&b);
    PyBuffer_Release(&sg);
    PyBuffer_Release(&pl);
    return result;
}

/* field(index, count, doc): a read-only descriptor for a message field, the
 * tuple's item at index (count 0) or its items index..index+count as a tuple (an
 * array). What property(itemgetter(...)) does, without its two calls: codec.py
 * puts one on every message class where this module is built. */
typedef struct {
    PyObject_HEAD
    Py_ssize_t index, count;
    PyObject *doc;
} field_t;

static PyObject *field_get(PyObject *self, PyObject *obj, PyObject *type) {
    (void)type;
    field_t *f = (field_t *)self;
    if (!obj) {
        Py_INCREF(self);
        return self;
    }
    if (!PyTuple_Check(obj)) {
        PyErr_SetString(PyExc_TypeError, "a message field read on a non-message");
        return NULL;
    }
    Py_ssize_t n = PyTuple_GET_SIZE(obj);
    if (f->count == 0) {
        if (f->index >= n) {
            PyErr_SetString(PyExc_IndexError, "message tuple too short for the field");
            return NULL;
        }
        PyObject *v = PyTuple_GET_ITEM(obj, f->index);
        Py_INCREF(v);
        return v;
    }
    return PyTuple_GetSlice(obj, f->index, f->index + f->count);
}

static int field_set(PyObject *self, PyObject *obj, PyObject *value) {
    (void)self;
    (void)obj;
    (void)value;
    PyErr_SetString(PyExc_AttributeError, "a message's fields are read-only");
    return -1;
}

static PyObject *field_new(PyTypeObject *type, PyObject *args, PyObject *kwds) {
    Py_ssize_t index, count;
    PyObject *doc = Py_None;
    static char *kw[] = {"index", "count", "doc", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "nn|O", kw, &index, &count, &doc))
        return NULL;
    if (index < 0 || count < 0) {
        PyErr_SetString(PyExc_ValueError, "field: index and count must be >= 0");
        return NULL;
    }
    field_t *f = (field_t *)type->tp_alloc(type, 0);
    if (!f) return NULL;
    f->index = index;
    f->count = count;
    Py_INCREF(doc);
    f->doc = doc;
    return (PyObject *)f;
}

static void field_dealloc(PyObject *self) {
    Py_XDECREF(((field_t *)self)->doc);
    Py_TYPE(self)->tp_free(self);
}

static PyObject *field_doc(PyObject *self, void *closure) {
    (void)closure;
    PyObject *d = ((field_t *)self)->doc;
    Py_INCREF(d);
    return d;
}

static PyGetSetDef field_getset[] = {
    {"__doc__", field_doc, NULL, NULL, NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject field_type = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "rotorlink.protocol._fastdecode.field",
    .tp_basicsize = sizeof(field_t),
    .tp_dealloc = field_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A message field: field(index, count, doc); count 0 for a scalar.",
    .tp_getset = field_getset,
    .tp_descr_get = field_get,
    .tp_descr_set = field_set,
    .tp_new = field_new,
};

static PyMethodDef methods[] = {
    {"setup", fd_setup, METH_VARARGS, "Per-id layouts and the CRC constants."},
    {"cobs_rows", fd_cobs_rows, METH_VARARGS,
     "COBS-decode and CRC k frames of one encoded length (batch.py)."},
    {"scan", fd_scan, METH_VARARGS,
     "Decode a whole capture's messages into rows (batch.py; see the source)."},
    {"feed", (PyCFunction)(void (*)(void))fd_feed, METH_FASTCALL,
     "The StreamDecoder's fast path for one read (see the comment in the source)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_fastdecode",
    "The streaming decoder's healthy-frame path in C (see codec.py).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__fastdecode(void) {
    if (!(s_feed_py = PyUnicode_InternFromString("_feed_py"))
        || !(s_resume = PyUnicode_InternFromString("_resume")))
        return NULL;
    if (PyType_Ready(&field_type) < 0 || PyType_Ready(&state_type) < 0) return NULL;
    PyObject *mod = PyModule_Create(&module);
    if (!mod) return NULL;
    Py_INCREF(&state_type);
    if (PyModule_AddObject(mod, "State", (PyObject *)&state_type) < 0) {
        Py_DECREF(&state_type);
        Py_DECREF(mod);
        return NULL;
    }
    Py_INCREF(&field_type);
    if (PyModule_AddObject(mod, "field", (PyObject *)&field_type) < 0) {
        Py_DECREF(&field_type);
        Py_DECREF(mod);
        return NULL;
    }
    PyObject *fn = PyCFunction_New(&method_def, NULL);
    PyObject *im = fn ? PyInstanceMethod_New(fn) : NULL;
    Py_XDECREF(fn);
    if (!im || PyModule_AddObject(mod, "method", im) < 0) {
        Py_XDECREF(im);
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
