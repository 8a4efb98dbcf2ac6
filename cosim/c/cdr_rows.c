/*
 * cdr_rows.c - the binary messages of the run log (cosim/cdr_log.py): MCAP Message records whose data
 * are ROS 2 CDR (little endian), one block of rows of every topic per call, in log-time order.
 *
 * For each row r and each topic in order, one record: the MCAP Message header (opcode 0x05, record
 * length, channel, sequence = first_sequence + r, log time = publish time = log_times[r]), the CDR
 * encapsulation header 00 01 00 00, then the topic's fields. A field is `size` bytes copied as they
 * are from src + r * stride to `offset` in the payload (after the encapsulation header): the caller
 * lays the fields out with CDR's alignment and hands columns whose element types are the CDR types
 * (float64, int32, bool as one byte, little endian like this machine), so a value is never converted;
 * the alignment padding is left as it is in `out`, which the caller zero-fills. A float64 field with
 * `known` set is NaN in a row whose flag byte there is 0 (the contact estimate's values while it is not
 * identifiable: unknown, as the JSON encoding leaves them out). A field with `names` set is a CDR string instead: the int32 at src is an
 * index into names (uint32 length including the terminating NUL, the characters, the NUL); strings
 * come last in a topic (what follows one would move with its length), which the caller checks.
 *
 * Between rows go the `extra` records (other topics, e.g. the 3D scene, already laid out with a hole
 * for the header): record k goes before row extra_rows[k] (rows at or after the rows count: after the
 * last row), in the order given, which must be sorted by extra_rows.
 *
 * For every record written, channels[i], times[i] and ends[i] (end offset in out) feed the chunk's
 * message index; the three arrays hold max_messages entries. No heap, no state: returns the bytes written, -1 when `cap` is too small (retry
 * larger), -2 for arguments it refuses (a negative size, a name index outside names, extra records
 * out of order or outside their buffer).
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#define CDR_API __attribute__((visibility("default")))

enum { MESSAGE_OPCODE = 0x05, HEADER_BYTES = 31, ENCAPSULATION_BYTES = 4 };

typedef struct {
    const char *src;          /* value of row 0 */
    int64_t stride;           /* bytes from one row's value to the next */
    int32_t size;             /* bytes copied per row (a fixed array: width x element size) */
    int32_t offset;           /* where they go in the CDR data, after the encapsulation header */
    const char *const *names; /* a string field: names[int32 at src]; NULL for copied bytes */
    int32_t n_names;
    int32_t pad;
    const char *known;        /* a float64 field that is NaN in rows whose byte here is 0; NULL: always copied */
    int64_t known_stride;
} cdr_field;

typedef struct {
    int32_t channel;
    int32_t fixed;       /* bytes of the CDR data up to its strings (encapsulation header excluded) */
    int32_t first_field; /* index of its first field in the field table */
    int32_t n_fields;
} cdr_topic;

static void put_header(char *p, uint64_t data_bytes, uint16_t channel, uint32_t sequence, int64_t t) {
    uint64_t length = 22 + data_bytes; /* channel, sequence, two times, data */
    p[0] = MESSAGE_OPCODE;
    memcpy(p + 1, &length, 8);
    memcpy(p + 9, &channel, 2);
    memcpy(p + 11, &sequence, 4);
    memcpy(p + 15, &t, 8);
    memcpy(p + 23, &t, 8);
}

/* n bytes from src to dst: the sizes of the log's fields as fixed-size copies the compiler inlines (a call
 * of memcpy per field cost more than the copy itself). */
static void copy_field(char *dst, const char *src, int32_t n) {
    switch (n) {
    case 1: *dst = *src; break;
    case 4: memcpy(dst, src, 4); break;
    case 8: memcpy(dst, src, 8); break;
    case 16: memcpy(dst, src, 16); break;
    case 24: memcpy(dst, src, 24); break;
    default: memcpy(dst, src, (size_t)n); break;
    }
}

static const double unknown = NAN;

/* One topic's record of row r at out + pos; returns its end, or -1 / -2 as cdr_records. */
static long put_topic(const cdr_topic *tp, const cdr_field *fields, long r, uint32_t sequence, int64_t t,
                      char *out, long pos, long cap) {
    long need = HEADER_BYTES + ENCAPSULATION_BYTES + tp->fixed;
    if (tp->fixed < 0) return -2;
    if (cap - pos < need) return -1;
    char *data = out + pos + HEADER_BYTES + ENCAPSULATION_BYTES;
    long size = tp->fixed;
    for (int f = tp->first_field; f < tp->first_field + tp->n_fields; f++) {
        const cdr_field *fd = &fields[f];
        const char *src = fd->src + r * fd->stride;
        if (fd->size < 0 || fd->offset < 0) return -2;
        if (fd->names == NULL) {
            if (fd->offset + fd->size > tp->fixed) return -2;
            if (fd->known != NULL && !fd->known[r * fd->known_stride]) {
                if (fd->size != 8) return -2;
                memcpy(data + fd->offset, &unknown, 8);
            } else {
                copy_field(data + fd->offset, src, fd->size);
            }
            continue;
        }
        int32_t k;
        memcpy(&k, src, 4);
        if (k < 0 || k >= fd->n_names) return -2;
        uint32_t len = (uint32_t)strlen(fd->names[k]) + 1;
        long at = (size + 3) & ~3L; /* uint32 alignment */
        if (cap - pos < HEADER_BYTES + ENCAPSULATION_BYTES + at + 4 + (long)len) return -1;
        memcpy(data + at, &len, 4);
        memcpy(data + at + 4, fd->names[k], len);
        size = at + 4 + (long)len;
    }
    char *rec = out + pos;
    put_header(rec, (uint64_t)(ENCAPSULATION_BYTES + size), (uint16_t)tp->channel, sequence, t);
    rec[HEADER_BYTES] = 0x00; /* CDR_LE: representation 0x0001, options 0 */
    rec[HEADER_BYTES + 1] = 0x01;
    rec[HEADER_BYTES + 2] = 0x00;
    rec[HEADER_BYTES + 3] = 0x00;
    return pos + HEADER_BYTES + ENCAPSULATION_BYTES + size;
}

CDR_API long cdr_records(long rows, const int64_t *log_times, uint32_t first_sequence, int n_topics,
                         const cdr_topic *topics, const cdr_field *fields, long n_extra, const char *extra,
                         long extra_len, const int64_t *extra_ends, const int64_t *extra_rows,
                         const uint16_t *extra_channels, const uint32_t *extra_sequences,
                         const int64_t *extra_times, char *out, long cap, uint16_t *channels, int64_t *times,
                         int64_t *ends, long max_messages) {
    long pos = 0, m = 0, e = 0;
    if (rows < 0 || n_topics < 0 || n_extra < 0 || cap < 0) return -2;
    if (max_messages < rows * (long)n_topics + n_extra) return -2; /* channels, times, ends too short */
    for (long r = 0; r <= rows; r++) {
        for (; e < n_extra && (extra_rows[e] <= r || r == rows); e++) {
            int64_t a = e ? extra_ends[e - 1] : 0, b = extra_ends[e];
            if (a < 0 || b < a + HEADER_BYTES || b > extra_len || (e && extra_rows[e] < extra_rows[e - 1]))
                return -2;
            if (cap - pos < b - a) return -1;
            memcpy(out + pos + HEADER_BYTES, extra + a + HEADER_BYTES, (size_t)(b - a - HEADER_BYTES));
            put_header(out + pos, (uint64_t)(b - a - HEADER_BYTES), extra_channels[e], extra_sequences[e],
                       extra_times[e]);
            pos += (long)(b - a);
            channels[m] = extra_channels[e];
            times[m] = extra_times[e];
            ends[m++] = pos;
        }
        if (r == rows) break;
        for (int i = 0; i < n_topics; i++) {
            long end = put_topic(&topics[i], fields, r, first_sequence + (uint32_t)r, log_times[r], out, pos, cap);
            if (end < 0) return end;
            pos = end;
            channels[m] = (uint16_t)topics[i].channel;
            times[m] = log_times[r];
            ends[m++] = pos;
        }
    }
    return pos;
}
