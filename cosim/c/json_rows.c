/*
 * json_rows.c - the JSON messages of the run log (cosim/run_data.py), one block of rows per call.
 *
 * Each row is literals[0] value[0] literals[1] ... value[n-1] literals[n], the values taken
 * from a row-major matrix of doubles and printed by kind:
 *
 *   JSON_NUMBER   exactly as C's and Python's "%.10g" (non-finite -> null)
 *   JSON_INTEGER  as "%d"
 *   JSON_BOOLEAN  true / false (non-zero / zero)
 *   JSON_NAME     names[value] (the literals around it carry the quotes)
 *   JSON_OPTIONAL a number as JSON_NUMBER, but left out with the literal before it when not
 *                 finite (that literal is then exactly ,"key": : an unknown value is absent)
 *
 * Numbers: "%.10g" is correctly rounded, and snprintf is slow (0.3-0.5 us). The fast path
 * scales |x| by a power of ten into s in [1e9, 1e10) with at most two correctly rounded
 * operations on exact powers of ten (relative error < 2.3e-16, i.e. |error| < 3e-6 on s),
 * rounds s to the 10 significant digits and lays them out with the %g rules (fixed notation
 * for decimal exponents -4..9, else d.ddde+XX; trailing zeros and a bare point removed).
 * Whenever s is within MARGIN of a rounding boundary (a half-integer, which is also where
 * the decimal exponent could change) or |x| is outside the range of exact scalings, the
 * number goes to snprintf instead, so the output is always that of "%.10g".
 *
 * Each row can be preceded by `gap` reserved bytes (left as they are), so that a caller can
 * lay a fixed-size record header before every message in the same buffer (the MCAP Message
 * records of the run log); ends[r] is the offset just after row r either way.
 *
 * json_gather copies records (byte ranges of one buffer) into another in a given order: the run
 * log interleaves the records of its topics by log time with it, a memcpy per record.
 *
 * No heap, no mutable state: the caller provides the output buffer; json_rows returns the
 * bytes written, -1 when `cap` is too small (nothing useful written; retry larger), -2 for
 * arguments it does not handle (too many columns, an integer out of range, a name index
 * outside names), for which the caller uses its reference encoder.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#define JSON_API __attribute__((visibility("default")))

enum { JSON_NUMBER = 0, JSON_INTEGER = 1, JSON_BOOLEAN = 2, JSON_NAME = 3, JSON_OPTIONAL = 4 };
enum { JSON_MAX_COLUMNS = 256, VALUE_BOUND = 24 }; /* longest number/integer: "-2.225073859e-308", 17 */

#define MARGIN 1e-3

/* s = a * 10^k with at most two correctly rounded operations on exact powers of ten; 0 if |k| > 44. */
static int scale(double a, int k, double *s) {
    static const double p10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                                   1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
    if (k >= 0) {
        if (k <= 22) *s = a * p10[k];
        else if (k <= 44) *s = (a * 1e22) * p10[k - 22];
        else return 0;
    } else {
        if (k >= -22) *s = a / p10[-k];
        else if (k >= -44) *s = (a / 1e22) / p10[-k - 22];
        else return 0;
    }
    return 1;
}

static int near_half(double s) { /* s in [0, 2^63) */
    double f = s - (double)(int64_t)s;
    return fabs(f - 0.5) < MARGIN;
}

static int slow_number(double x, char *p) {
    char tmp[40];
    int len = snprintf(tmp, sizeof tmp, "%.10g", x);
    if (len < 0 || len >= (int)sizeof tmp) return -1;
    for (int i = 0; i < len; i++) /* a decimal comma of some LC_NUMERIC; Python never uses one */
        if (!((tmp[i] >= '0' && tmp[i] <= '9') || tmp[i] == '-' || tmp[i] == '+' || tmp[i] == 'e')) tmp[i] = '.';
    memcpy(p, tmp, (size_t)len);
    return len;
}

/* "%.10g" of a finite x into p (at least VALUE_BOUND bytes); returns the length. */
static int format_number(double x, char *p) {
    char *const p0 = p;
    if (x == 0.0) {
        if (signbit(x)) *p++ = '-';
        *p++ = '0';
        return (int)(p - p0);
    }
    double a = fabs(x);
    uint64_t bits;
    memcpy(&bits, &a, sizeof bits);
    int b = (int)(bits >> 52) - 1023; /* a in [2^b, 2^(b+1)) (a normal; subnormals are out of range) */
    if (b < -120 || b > 170) return slow_number(x, p);
    /* e ~ floor(b log10 2), off by at most one; corrected below */
    int e = b >= 0 ? (b * 1233) >> 12 : -((-b * 1233 + 4095) >> 12);
    double s = 0.0;
    int iter;
    for (iter = 0; iter < 3; iter++) {
        if (!scale(a, 9 - e, &s) || near_half(s)) return slow_number(x, p);
        if (s < 999999999.5) e--;
        else if (s >= 9999999999.5) e++;
        else break;
    }
    if (iter == 3) return slow_number(x, p);
    int64_t d = (int64_t)(s + 0.5); /* 1e9 <= d < 1e10: the 10 digits, the first of weight 10^e */
    static const char pairs[201] = "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
                                   "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
                                   "8081828384858687888990919293949596979899";
    char dig[10];
    uint32_t hi = (uint32_t)(d / 100000), lo = (uint32_t)(d % 100000);
    dig[9] = (char)('0' + lo % 10);
    lo /= 10;
    memcpy(dig + 7, pairs + 2 * (lo % 100), 2);
    memcpy(dig + 5, pairs + 2 * (lo / 100), 2);
    dig[4] = (char)('0' + hi % 10);
    hi /= 10;
    memcpy(dig + 2, pairs + 2 * (hi % 100), 2);
    memcpy(dig, pairs + 2 * (hi / 100), 2);
    int nd = 10;
    while (nd > 1 && dig[nd - 1] == '0') nd--;
    if (x < 0) *p++ = '-';
    if (e >= -4 && e < 10) {
        if (e >= 0) {
            memcpy(p, dig, (size_t)(e + 1));
            p += e + 1;
            if (nd > e + 1) {
                *p++ = '.';
                memcpy(p, dig + e + 1, (size_t)(nd - e - 1));
                p += nd - e - 1;
            }
        } else {
            *p++ = '0';
            *p++ = '.';
            for (int i = 0; i < -e - 1; i++) *p++ = '0';
            memcpy(p, dig, (size_t)nd);
            p += nd;
        }
    } else {
        *p++ = dig[0];
        if (nd > 1) {
            *p++ = '.';
            memcpy(p, dig + 1, (size_t)(nd - 1));
            p += nd - 1;
        }
        *p++ = 'e';
        *p++ = e < 0 ? '-' : '+';
        int ae = e < 0 ? -e : e;
        if (ae >= 100) *p++ = (char)('0' + ae / 100);
        *p++ = (char)('0' + ae / 10 % 10);
        *p++ = (char)('0' + ae % 10);
    }
    return (int)(p - p0);
}

static int format_integer(long long v, char *p) {
    char tmp[24];
    int n = 0;
    unsigned long long u = v < 0 ? 0ULL - (unsigned long long)v : (unsigned long long)v;
    do {
        tmp[n++] = (char)('0' + u % 10);
        u /= 10;
    } while (u);
    int len = 0;
    if (v < 0) p[len++] = '-';
    while (n) p[len++] = tmp[--n];
    return len;
}

/* One number as the Python encoder writes it: "%.10g", or null when not finite. */
JSON_API int json_number(double x, char *out) {
    if (!isfinite(x)) {
        memcpy(out, "null", 4);
        return 4;
    }
    return format_number(x, out);
}

JSON_API long json_rows(const double *values, long rows, int n, const int *kinds, const char *const *literals,
                        const char *const *names, int n_names, int sep, int gap, char *out, long cap,
                        int64_t *ends) {
    size_t lit_len[JSON_MAX_COLUMNS + 1];
    size_t name_len[JSON_MAX_COLUMNS];
    if (n < 0 || n > JSON_MAX_COLUMNS || n_names < 0 || n_names > JSON_MAX_COLUMNS || rows < 0 || cap < 0 || gap < 0)
        return -2;
    size_t name_max = 5; /* "false" */
    for (int j = 0; j < n_names; j++) {
        name_len[j] = strlen(names[j]);
        if (name_len[j] > name_max) name_max = name_len[j];
    }
    size_t row_bound = 1 + (size_t)gap; /* separator, reserved header */
    for (int j = 0; j <= n; j++) {
        lit_len[j] = strlen(literals[j]);
        row_bound += lit_len[j];
    }
    for (int j = 0; j < n; j++) row_bound += kinds[j] == JSON_NAME ? name_max : VALUE_BOUND;

    long pos = 0;
    for (long r = 0; r < rows; r++) {
        if ((size_t)(cap - pos) < row_bound) return -1;
        const double *v = values + r * (long)n;
        char *p = out + pos + gap;
        for (int j = 0; j < n; j++) {
            memcpy(p, literals[j], lit_len[j]);
            p += lit_len[j];
            double x = v[j];
            switch (kinds[j]) {
            case JSON_OPTIONAL:
                if (!isfinite(x)) {
                    p -= lit_len[j]; /* neither key nor value */
                    break;
                }
                /* fall through */
            case JSON_NUMBER:
                if (isfinite(x)) {
                    int len = format_number(x, p);
                    if (len < 0) return -2;
                    p += len;
                } else {
                    memcpy(p, "null", 4);
                    p += 4;
                }
                break;
            case JSON_INTEGER:
                if (!(x >= -9.2e18 && x <= 9.2e18) || x != floor(x)) return -2;
                p += format_integer((long long)x, p);
                break;
            case JSON_BOOLEAN:
                if (x != 0.0) {
                    memcpy(p, "true", 4);
                    p += 4;
                } else {
                    memcpy(p, "false", 5);
                    p += 5;
                }
                break;
            case JSON_NAME: {
                if (!(x >= 0.0 && x < (double)n_names) || x != floor(x)) return -2;
                int k = (int)x;
                memcpy(p, names[k], name_len[k]);
                p += name_len[k];
                break;
            }
            default:
                return -2;
            }
        }
        memcpy(p, literals[n], lit_len[n]);
        p += lit_len[n];
        pos = (long)(p - out);
        if (ends) ends[r] = pos;
        if (sep >= 0) out[pos++] = (char)sep;
    }
    return pos;
}

/* out = src[starts[order[0]]:ends[order[0]]] + src[starts[order[1]]:...] + ...; returns the bytes written,
 * -2 for a range outside [0, src_len] or an index outside [0, n), -1 when `cap` is too small. */
JSON_API long json_gather(const char *src, long src_len, const int64_t *starts, const int64_t *ends,
                          const int64_t *order, long n, char *out, long cap) {
    long pos = 0;
    if (n < 0 || src_len < 0 || cap < 0) return -2;
    for (long i = 0; i < n; i++) {
        int64_t k = order[i];
        if (k < 0 || k >= n) return -2;
        int64_t a = starts[k], b = ends[k];
        if (a < 0 || b < a || b > src_len) return -2;
        if (b - a > cap - pos) return -1;
        memcpy(out + pos, src + a, (size_t)(b - a));
        pos += (long)(b - a);
    }
    return pos;
}
