/* The streaming decoder's healthy-frame path in C (optional: codec.py falls back
 * to its pure-Python paths when this module is not built; `make proto-ext`).
 *
 * method(decoder, data), installed as StreamDecoder.feed, takes a read on the
 * decoder's own state (_pend, _over, _expected, frames_ok, seq_gaps) and builds
 * the typed message of every frame the read completes that is a fixed-size
 * catalogue message of its length with a good CRC: COBS decode, CRC-32 (zlib's),
 * then the message class's tuple filled straight from the bytes by the per-id
 * layout codec.py passes to setup(). It stops at the first frame that is anything
 * else and hands the rest to the Python decoder, which judges that frame (and
 * counts its error) exactly as it would have: this module only ever delivers
 * what the Python path would deliver, with the same counters.
 *
 * Why C: at the reads a serial port or a CAN bus hands over (8 to 64 bytes, one
 * or two frames), a frame costs about ten Python-level calls and a tuple copy
 * (struct.unpack, then the class) and a read a Python frame; here a read is one
 * C call.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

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
    uint8_t skip[MAX_VALUES];    /* pad bytes before each value */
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

/* One Python value of the given code at p (little-endian). */
static PyObject *value_at(char code, const uint8_t *p) {
    switch (code) {
    case 'B': return PyLong_FromLong(p[0]);
    case 'b': return PyLong_FromLong((int8_t)p[0]);
    case 'H': return PyLong_FromLong((long)(p[0] | (p[1] << 8)));
    case 'h': return PyLong_FromLong((int16_t)(uint16_t)(p[0] | (p[1] << 8)));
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
        int size = 2, count = 0, pad = 0;
        for (const char *c = fmt; *c; c++) {
            if (*c == '<') continue;
            int rep = 0;
            while (*c >= '0' && *c <= '9') rep = rep * 10 + (*c++ - '0');
            if (!*c) break;
            if (rep == 0) rep = 1;
            if (*c == 'x') {
                pad += rep;
                size += rep;
                continue;
            }
            int vs = value_size(*c);
            if (vs < 0 || count + rep > MAX_VALUES) {
                PyErr_Format(PyExc_ValueError, "_fastdecode.setup: format %s", fmt);
                goto fail;
            }
            for (int k = 0; k < rep; k++) {
                lay->codes[count] = *c;
                lay->skip[count] = (uint8_t)pad;
                pad = 0;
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
    PyObject *t = lay->cls->tp_alloc(lay->cls, 2 + lay->nvals);
    if (!t) return NULL;
    PyObject *v;
    if (!(v = PyLong_FromLong(raw[0]))) goto fail;
    PyTuple_SET_ITEM(t, 0, v);
    if (!(v = PyLong_FromLong(raw[1]))) goto fail;
    PyTuple_SET_ITEM(t, 1, v);
    const uint8_t *p = raw + 2;
    for (int k = 0; k < lay->nvals; k++) {
        char code = lay->codes[k];
        p += lay->skip[k];
        if (!(v = value_at(code, p))) goto fail;
        PyTuple_SET_ITEM(t, 2 + k, v);
        p += value_size(code);
    }
    /* it holds only ints and floats, so it can be in no reference cycle: the
     * collector need not look at it (CPython untracks such tuples itself, later) */
    PyObject_GC_UnTrack(t);
    return t;
fail:
    Py_DECREF(t);
    return NULL;
}

static PyObject *s_pend, *s_over, *s_expected, *s_frames_ok, *s_seq_gaps, *empty;

/* The decoder's state lives in its instance dict: read and written there
 * directly (a dict lookup of an interned name), not through attribute lookup. */
static PyObject *get(PyObject *dict, PyObject *name) {
    PyObject *v = PyDict_GetItemWithError(dict, name);
    if (!v) {
        if (!PyErr_Occurred()) PyErr_SetObject(PyExc_AttributeError, name);
        return NULL;
    }
    Py_INCREF(v);
    return v;
}

/* dict[name] += add */
static int add_to(PyObject *dict, PyObject *name, long add) {
    PyObject *v = get(dict, name);
    if (!v) return -1;
    PyObject *a = PyLong_FromLong(add);
    PyObject *sum = a ? PyNumber_Add(v, a) : NULL;
    Py_DECREF(v);
    Py_XDECREF(a);
    if (!sum) return -1;
    int rc = PyDict_SetItem(dict, name, sum);
    Py_DECREF(sum);
    return rc;
}

static PyObject *feed_state(PyObject *st, PyObject *data);

/* feed(decoder, data) -> list | (list, rest) | None
 *
 * The StreamDecoder's fast path for one read of bytes, on the decoder's own state
 * (_pend, _over, _expected, frames_ok, seq_gaps):
 * - None: nothing was changed and the Python path must take the read (the
 *   sequence is not known yet, an oversized frame is being discarded, or the
 *   frame in progress would outgrow 247 bytes);
 * - a list: every frame the read completes was a healthy fixed-size frame, all
 *   delivered, and _pend holds the frame in progress;
 * - (list, rest): the frames before rest were delivered (state updated, _pend
 *   emptied); rest starts with a frame that the Python path must judge. */
static PyObject *fd_feed(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 2 || !PyBytes_CheckExact(args[1])) {
        PyErr_SetString(PyExc_TypeError, "_fastdecode.feed(decoder, bytes)");
        return NULL;
    }
    if (!ready) {
        PyErr_SetString(PyExc_RuntimeError, "_fastdecode.feed before setup");
        return NULL;
    }
    PyObject *dict = PyObject_GenericGetDict(args[0], NULL);
    if (!dict) return NULL;
    PyObject *r = feed_state(dict, args[1]);
    Py_DECREF(dict);
    return r;
}

static PyObject *feed_state(PyObject *st, PyObject *data) {
    PyObject *pend = NULL, *buf = NULL, *out = NULL, *rest = NULL;
    PyObject *over = get(st, s_over);
    if (!over) return NULL;
    int is_over = PyObject_IsTrue(over);
    Py_DECREF(over);
    if (is_over < 0) return NULL;
    Py_ssize_t dn = PyBytes_GET_SIZE(data);
    const char *dp = PyBytes_AS_STRING(data);
    int has_zero = memchr(dp, 0, (size_t)dn) != NULL;
    if (is_over) {
        if (has_zero) Py_RETURN_NONE;
        return PyList_New(0);    /* still discarding: nothing to keep */
    }
    pend = get(st, s_pend);
    if (!pend) return NULL;
    if (!PyBytes_CheckExact(pend)) {
        Py_DECREF(pend);
        Py_RETURN_NONE;
    }
    Py_ssize_t pn = PyBytes_GET_SIZE(pend);
    if (!has_zero) {
        if (pn + dn > MAX_COLLECTED) {
            Py_DECREF(pend);
            Py_RETURN_NONE;
        }
        PyObject *np = pn ? PyBytes_FromStringAndSize(NULL, pn + dn) : (Py_INCREF(data), data);
        if (np && pn) {
            memcpy(PyBytes_AS_STRING(np), PyBytes_AS_STRING(pend), (size_t)pn);
            memcpy(PyBytes_AS_STRING(np) + pn, dp, (size_t)dn);
        }
        Py_DECREF(pend);
        if (!np) return NULL;
        int rc = PyDict_SetItem(st, s_pend, np);
        Py_DECREF(np);
        return rc < 0 ? NULL : PyList_New(0);
    }
    PyObject *e = get(st, s_expected);
    if (!e) goto error;
    long expected = PyLong_AsLong(e);
    Py_DECREF(e);
    if (expected == -1 && PyErr_Occurred()) goto error;
    if (expected < 0 || expected > 255) {
        Py_DECREF(pend);
        Py_RETURN_NONE;
    }
    const uint8_t *p;
    Py_ssize_t n;
    uint8_t stack[2048];   /* the frame in progress and a small read, joined */
    if (pn && pn + dn <= (Py_ssize_t)sizeof stack) {
        memcpy(stack, PyBytes_AS_STRING(pend), (size_t)pn);
        memcpy(stack + pn, dp, (size_t)dn);
        p = stack;
        n = pn + dn;
    } else if (pn) {
        buf = PyBytes_FromStringAndSize(NULL, pn + dn);
        if (!buf) goto error;
        memcpy(PyBytes_AS_STRING(buf), PyBytes_AS_STRING(pend), (size_t)pn);
        memcpy(PyBytes_AS_STRING(buf) + pn, dp, (size_t)dn);
        p = (const uint8_t *)PyBytes_AS_STRING(buf);
        n = pn + dn;
    } else {
        p = (const uint8_t *)dp;
        n = dn;
    }
    Py_ssize_t pos = 0;
    long gaps = 0, frames = 0;
    int exp = (int)expected, stopped = 0;
    out = PyList_New(0);
    if (!out) goto error;
    uint8_t raw[MAX_COLLECTED];
    for (;;) {
        const uint8_t *q = memchr(p + pos, 0, (size_t)(n - pos));
        if (!q) break;
        Py_ssize_t end = q - p, len = end - pos;
        stopped = 1;
        if (len < MIN_FRAME + 1 || len > MAX_COLLECTED) break;
        /* COBS: code c, then c-1 data bytes, then a 0x00 unless c is 0xFF or the
         * block ends the frame. The input holds no 0x00 (cut at them). */
        Py_ssize_t i = pos, r = 0;
        int ok = 1;
        while (i < end) {
            unsigned code = p[i++];
            Py_ssize_t blk = (Py_ssize_t)code - 1;
            if (i + blk > end) {
                ok = 0;
                break;
            }
            memcpy(raw + r, p + i, (size_t)blk);
            r += blk;
            i += blk;
            if (i < end && code != 0xFF) raw[r++] = 0;
        }
        if (!ok || r < 2) break;
        const layout_t *lay = &layouts[raw[1]];
        if (!lay->cls || r != lay->raw_len
            || crc32_update(crc_init, raw, (size_t)r) != crc_residue)
            break;
        PyObject *m = build(lay, raw);
        if (!m) goto error;
        if (PyList_Append(out, m) < 0) {
            Py_DECREF(m);
            goto error;
        }
        Py_DECREF(m);
        gaps += (raw[0] - exp) & 0xFF;
        exp = (raw[0] + 1) & 0xFF;
        frames++;
        pos = end + 1;
        stopped = 0;
    }
    if (!stopped && n - pos > MAX_COLLECTED) stopped = 1;  /* Python sets _over */
    rest = PyBytes_FromStringAndSize((const char *)p + pos, n - pos);
    if (!rest) goto error;
    if (frames) {
        PyObject *x = PyLong_FromLong(exp);
        if (!x) goto error;
        int rc = PyDict_SetItem(st, s_expected, x);
        Py_DECREF(x);
        if (rc < 0 || add_to(st, s_frames_ok, frames) < 0
            || (gaps && add_to(st, s_seq_gaps, gaps) < 0))
            goto error;
    }
    if (PyDict_SetItem(st, s_pend, stopped ? empty : rest) < 0) goto error;
    Py_DECREF(pend);
    Py_XDECREF(buf);
    if (!stopped) {
        Py_DECREF(rest);
        return out;
    }
    return Py_BuildValue("(NN)", out, rest);
error:
    Py_XDECREF(pend);
    Py_XDECREF(buf);
    Py_XDECREF(out);
    Py_XDECREF(rest);
    return NULL;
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
        Py_ssize_t i = 0, r = 0;
        int valid = 1;
        while (i < L) {
            unsigned code = f[i++];
            Py_ssize_t blk = (Py_ssize_t)code - 1;
            if (code == 0 || i + blk > L) {
                valid = 0;
                break;
            }
            memcpy(row + r, f + i, (size_t)blk);
            r += blk;
            i += blk;
            if (i < L) {
                if (code == 0xFF || r >= n) {    /* cannot be a frame of L-1 bytes */
                    valid = 0;
                    break;
                }
                row[r++] = 0;
            }
        }
        if (valid && r != n) valid = 0;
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
    if (!(s_pend = PyUnicode_InternFromString("_pend"))
        || !(s_over = PyUnicode_InternFromString("_over"))
        || !(s_expected = PyUnicode_InternFromString("_expected"))
        || !(s_frames_ok = PyUnicode_InternFromString("frames_ok"))
        || !(s_seq_gaps = PyUnicode_InternFromString("seq_gaps"))
        || !(s_feed_py = PyUnicode_InternFromString("_feed_py"))
        || !(s_resume = PyUnicode_InternFromString("_resume"))
        || !(empty = PyBytes_FromStringAndSize(NULL, 0)))
        return NULL;
    if (PyType_Ready(&field_type) < 0) return NULL;
    PyObject *mod = PyModule_Create(&module);
    if (!mod) return NULL;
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
