/* The CPU kernels of field/sparse_grid.py: the trilinear gather's forward pass, and LazyAdam's sparse step.
 *
 * nerftwin_gather: out[n] = sum_k weights[n, k] table[index[n, k]] (rows of C floats), in threads over n; the
 * reference is _weighted_rows (index_select and bmm).
 *
 * nerftwin_lazy_adam: one step of LazyAdam on a (V, C) table from an uncoalesced sparse gradient.
 * The gradient's rows (N) and values (N, C) are summed into `scratch` (V, C, all zero on entry and on
 * return), the rows they touch marked in `touched` (V bytes, zero on entry and on return), and Adam
 * updates those rows only:
 *   m = beta1 m + (1 - beta1) g,  v = beta2 v + (1 - beta2) g^2,  p -= lr (m / bias1) / (sqrt(v / bias2) + eps).
 * The PyTorch LazyAdam is its reference. Each of `threads` POSIX threads owns a range of rows: it reads
 * every gradient entry and sums those of its rows, so no two threads write one row.
 */
#include <math.h>
#include <pthread.h>
#include <stdint.h>

typedef struct {
    const float *table, *weights;
    const int64_t *index;
    float *out;
    int64_t channels, corners, start, end;
} Gather;

static void *gather_part(void *arg) {
    const Gather *g = (const Gather *)arg;
    const int64_t c = g->channels, k = g->corners;
    for (int64_t n = g->start; n < g->end; n++) {
        float *out = g->out + n * c;
        for (int64_t j = 0; j < c; j++) out[j] = 0.0f;
        for (int64_t corner = 0; corner < k; corner++) {
            const float w = g->weights[n * k + corner];
            const float *row = g->table + g->index[n * k + corner] * c;
            for (int64_t j = 0; j < c; j++) out[j] += w * row[j];
        }
    }
    return NULL;
}

/* Returns 0, or 2 for an index outside the table. */
int nerftwin_gather(int64_t n_rows, int64_t channels, const float *table, int64_t n, int64_t corners,
                    const int64_t *index, const float *weights, float *out, int threads) {
    for (int64_t i = 0; i < n * corners; i++)
        if (index[i] < 0 || index[i] >= n_rows) return 2;
    if (threads < 1) threads = 1;
    if (threads > 64) threads = 64;
    Gather parts[64];
    pthread_t ids[64];
    for (int t = 0; t < threads; t++)
        parts[t] = (Gather){table, weights, index, out, channels, corners, n * t / threads, n * (t + 1) / threads};
    int started = 0;
    for (int t = 1; t < threads; t++) {
        if (pthread_create(&ids[t], NULL, gather_part, &parts[t]) != 0) break;
        started = t;
    }
    for (int t = started + 1; t < threads; t++) gather_part(&parts[t]);
    gather_part(&parts[0]);
    for (int t = 1; t <= started; t++) pthread_join(ids[t], NULL);
    return 0;
}

typedef struct {
    int64_t n_rows, channels, n_grad, row_start, row_end;
    float *param, *exp_avg, *exp_avg_sq, *scratch;
    uint8_t *touched;
    const int64_t *grad_rows;
    const float *grad_values;
    float lr, beta1, beta2, eps, bias1, bias2;
} Part;

static void *adam_part(void *arg) {
    Part *p = (Part *)arg;
    const int64_t c = p->channels;
    for (int64_t i = 0; i < p->n_grad; i++) {
        const int64_t row = p->grad_rows[i];
        if (row < p->row_start || row >= p->row_end) continue;
        p->touched[row] = 1;
        float *into = p->scratch + row * c;
        const float *value = p->grad_values + i * c;
        for (int64_t j = 0; j < c; j++) into[j] += value[j];
    }
    for (int64_t row = p->row_start; row < p->row_end; row++) {
        if (!p->touched[row]) continue;
        p->touched[row] = 0;
        float *g = p->scratch + row * c, *m = p->exp_avg + row * c, *v = p->exp_avg_sq + row * c;
        float *w = p->param + row * c;
        for (int64_t j = 0; j < c; j++) {
            m[j] = m[j] * p->beta1 + (1.0f - p->beta1) * g[j];
            v[j] = v[j] * p->beta2 + (1.0f - p->beta2) * g[j] * g[j];
            w[j] -= p->lr * ((m[j] / p->bias1) / (sqrtf(v[j] / p->bias2) + p->eps));
            g[j] = 0.0f;
        }
    }
    return NULL;
}

/* Returns 0, or 2 for a bad argument. */
int nerftwin_lazy_adam(int64_t n_rows, int64_t channels, float *param, float *exp_avg, float *exp_avg_sq,
                       float *scratch, uint8_t *touched, int64_t n_grad, const int64_t *grad_rows,
                       const float *grad_values, float lr, float beta1, float beta2, float eps, float bias1,
                       float bias2, int threads) {
    if (n_rows < 0 || channels < 1 || n_grad < 0) return 2;
    for (int64_t i = 0; i < n_grad; i++)
        if (grad_rows[i] < 0 || grad_rows[i] >= n_rows) return 2;
    if (threads < 1) threads = 1;
    if (threads > 64) threads = 64;
    Part parts[64];
    pthread_t ids[64];
    for (int t = 0; t < threads; t++) {
        parts[t] = (Part){n_rows, channels, n_grad, n_rows * t / threads, n_rows * (t + 1) / threads, param, exp_avg,
                          exp_avg_sq, scratch, touched, grad_rows, grad_values, lr, beta1, beta2, eps, bias1, bias2};
    }
    int started = 0;
    for (int t = 1; t < threads; t++) {
        if (pthread_create(&ids[t], NULL, adam_part, &parts[t]) != 0) break;
        started = t;
    }
    for (int t = started + 1; t < threads; t++) adam_part(&parts[t]); /* threads that could not start */
    adam_part(&parts[0]);
    for (int t = 1; t <= started; t++) pthread_join(ids[t], NULL);
    return 0;
}
