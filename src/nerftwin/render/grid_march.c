/* Rendering of a density + SH-colour grid along rays, one ray at a time (no gradient).
 *
 * The same samples, densities, weights and outputs as the fast field's PyTorch rendering path
 * (field/fast.py: FastModel.render_rays without gradient, contraction "none"), which is its reference:
 * samples every `step` from the ray's entry into the occupied box, kept where the nearest grid point
 * is occupied; pass 1 finds each sample's transmittance and drops those behind T <= termination (the
 * march stops there) and those of optical depth <= 1e-7; pass 2 composites the survivors, looks the
 * colour up for samples of weight > colour_min_weight and gives the expected, median and quartile depths.
 *
 * Grids are flat, x slowest then y then z: density (V), colour (V, 3 * n_sh), occupancy (V) bytes, and
 * `blocks`, the occupancy of blocks of block³ grid points: a ray crosses an empty block in one stride.
 * Rays are split over `threads` POSIX threads that take blocks of rays in turn.
 */
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>

typedef struct {
    int64_t n_rays;
    const float *origins, *directions, *near, *far, *background; /* (R, 3), (R, 3), (R), (R), (R, 3) */
    const float *density, *colour;                                  /* (V), (V, 3 n_sh) */
    const uint8_t *occupancy;                                       /* (V) */
    const uint8_t *blocks; /* (ceil(X / block), ...): any point of the block occupied */
    int64_t shape[3], block_shape[3], block;
    int n_sh;
    float box_min[3], box_max[3], occupied_min[3], occupied_max[3];
    float step, shift, unit, termination, colour_min_weight;
    float *rgb, *accumulation, *depth, *depth_median, *depth_spread; /* (R, 3), (R) ... */
    int64_t *samples;                                                /* (R) samples kept per ray */
    const float *jitter;   /* marching only: (R) each ray's sample offset in steps */
    const int64_t *offsets; /* marching only: (R + 1) where each ray's samples go in t_out */
    float *t_out;           /* marching only: (offsets[R]) the kept samples' distances */
    atomic_long next;
    int failed;
} Job;

typedef struct {
    float t, sigma, optical, trans, w; /* trans and w: pass 2's */
} Sample;

#define BLOCK 256
#define SH_C0 0.28209479177387814f
#define SH_C1 0.4886025119029199f

static inline float softplus(float x) { return x > 20.0f ? x : log1pf(expf(x)); }

static inline float sigmoid(float x) { return 1.0f / (1.0f + expf(-x)); }

/* continuous grid coordinates of a point, clamped to the grid */
static inline void grid_coords(const Job *job, const float p[3], float u[3]) {
    for (int a = 0; a < 3; a++) {
        float v = (p[a] - job->box_min[a]) / (job->box_max[a] - job->box_min[a]) * (float)(job->shape[a] - 1);
        float top = (float)(job->shape[a] - 1);
        u[a] = v < 0.0f ? 0.0f : (v > top ? top : v);
    }
}

/* the cell's first corner (flat) and the three axes' fractions */
static inline int64_t cell_of(const Job *job, const float u[3], float f[3]) {
    int64_t b[3];
    for (int a = 0; a < 3; a++) {
        int64_t base = (int64_t)floorf(u[a]);
        if (base > job->shape[a] - 2) base = job->shape[a] - 2;
        b[a] = base;
        f[a] = u[a] - (float)base;
    }
    return (b[0] * job->shape[1] + b[1]) * job->shape[2] + b[2];
}

static inline void corner_weights(const Job *job, const float f[3], int64_t first, int64_t index[8], float w[8]) {
    const int64_t sy = job->shape[2], sx = job->shape[1] * job->shape[2];
    int k = 0;
    for (int dx = 0; dx < 2; dx++)
        for (int dy = 0; dy < 2; dy++)
            for (int dz = 0; dz < 2; dz++, k++) {
                index[k] = first + dx * sx + dy * sy + dz;
                w[k] = (dx ? f[0] : 1.0f - f[0]) * (dy ? f[1] : 1.0f - f[1]) * (dz ? f[2] : 1.0f - f[2]);
            }
}

static inline int occupied(const Job *job, const float p[3]) {
    int64_t c[3];
    for (int a = 0; a < 3; a++) {
        float v = (p[a] - job->box_min[a]) / (job->box_max[a] - job->box_min[a]) * (float)(job->shape[a] - 1);
        int64_t r = (int64_t)nearbyintf(v); /* half to even, as torch.round */
        if (r < 0) r = 0;
        if (r > job->shape[a] - 1) r = job->shape[a] - 1;
        c[a] = r;
    }
    return job->occupancy[(c[0] * job->shape[1] + c[1]) * job->shape[2] + c[2]] != 0;
}

/* Where a ray leaves the empty block of grid points nearest to its point p at distance t: a distance before
 * which every sample's nearest grid point is in that block (with a margin), or t where the block is occupied
 * or p lies outside the grid. */
static inline float block_exit(const Job *job, const float p[3], const float d[3], float t) {
    int64_t b[3];
    float t_out = INFINITY;
    for (int a = 0; a < 3; a++) {
        const float size = job->box_max[a] - job->box_min[a], top = (float)(job->shape[a] - 1);
        const float u = (p[a] - job->box_min[a]) / size * top;
        if (!(u >= 0.0f && u <= top)) return t;
        b[a] = (int64_t)nearbyintf(u) / job->block;
        /* the block's points round from u in [b B - 0.5, (b + 1) B - 0.5); a margin of 1e-3 grid spacings */
        const float du = d[a] / size * top;
        const float edge = du > 0.0f ? (float)((b[a] + 1) * job->block) - 0.5f - 1e-3f
                                     : (float)(b[a] * job->block) - 0.5f + 1e-3f;
        if (du != 0.0f) {
            const float reach = (edge - u) / du;
            if (reach < t_out) t_out = reach;
        }
    }
    const int64_t index = (b[0] * job->block_shape[1] + b[1]) * job->block_shape[2] + b[2];
    if (job->blocks[index]) return t;
    return t_out > 0.0f ? t + t_out : t;
}

static void sh_basis(const float d[3], int n_sh, float out[9]) {
    const float x = d[0], y = d[1], z = d[2];
    out[0] = SH_C0;
    if (n_sh >= 4) {
        out[1] = -SH_C1 * y;
        out[2] = SH_C1 * z;
        out[3] = -SH_C1 * x;
    }
    if (n_sh >= 9) {
        out[4] = 1.0925484305920792f * x * y;
        out[5] = -1.0925484305920792f * y * z;
        out[6] = 0.31539156525252005f * (2.0f * z * z - x * x - y * y);
        out[7] = -1.0925484305920792f * x * z;
        out[8] = 0.5462742152960396f * (x * x - y * y);
    }
}

/* entry (>= 0) and exit distances of a ray through the box (render/samplers.py: ray_aabb) */
static void ray_box(const float o[3], const float d[3], const float lo[3], const float hi[3], float *enter,
                    float *exit) {
    float t_enter = -INFINITY, t_exit = INFINITY;
    for (int a = 0; a < 3; a++) {
        float safe = fabsf(d[a]) < 1e-12f ? 1e-12f : d[a];
        float inv = 1.0f / safe;
        float t0 = (lo[a] - o[a]) * inv, t1 = (hi[a] - o[a]) * inv;
        float a0 = t0 < t1 ? t0 : t1, a1 = t0 < t1 ? t1 : t0;
        if (a0 > t_enter) t_enter = a0;
        if (a1 < t_exit) t_exit = a1;
    }
    *enter = t_enter > 0.0f ? t_enter : 0.0f;
    *exit = t_exit;
}

/* The samples lo + (k + jitter) step of ray r below its count whose grid point is occupied; their densities and
 * transmittance; those before the transmittance falls to the termination and of optical depth > 1e-7 go to
 * `out` (room for `count` samples). Returns how many. */
static int64_t pass_one(const Job *job, int64_t r, float lo, float jitter, int64_t count, Sample *out) {
    const float *o = job->origins + 3 * r, *d = job->directions + 3 * r;
    const float step = job->step;
    int64_t m = 0;
    double before = 0.0;
    for (int64_t k = 0; k < count; k++) {
        const float t = lo + ((float)k + jitter) * step;
        const float p[3] = {o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t};
        if (!occupied(job, p)) {
            const float t_out = block_exit(job, p, d, t);
            if (t_out > t) { /* every sample before t_out lies in an empty block: go to the first one after */
                const float next = ceilf((t_out - lo) / step - jitter) - 1.0f;
                if (next > (float)k) k = next < (float)count ? (int64_t)next : count;
            }
            continue;
        }
        float u[3], f[3], w[8];
        int64_t index[8];
        grid_coords(job, p, u);
        corner_weights(job, f, cell_of(job, u, f), index, w);
        float raw = 0.0f;
        for (int c = 0; c < 8; c++) raw += w[c] * job->density[index[c]];
        const float sigma = softplus(raw + job->shift) * job->unit;
        const float optical = sigma * step;
        const float trans = expf((float)(-before));
        before += optical;
        if (!(trans > job->termination)) break; /* transmittance only falls from here */
        if (!(optical > 1e-7f)) continue;
        out[m++] = (Sample){t, sigma, optical, 0.0f, 0.0f};
    }
    return m;
}

/* the ray's samples: from its entry into the occupied box (or near), `count` of them before its exit (or far) */
static int64_t ray_span(const Job *job, int64_t r, float jitter, float *lo) {
    const float *o = job->origins + 3 * r, *d = job->directions + 3 * r;
    float enter, exit;
    ray_box(o, d, job->occupied_min, job->occupied_max, &enter, &exit);
    const float near = job->near[r], far = job->far[r];
    *lo = near > enter ? near : enter;
    const float hi = far < exit ? far : exit;
    const float n = ceilf((hi - *lo) / job->step - jitter);
    return n > 0.0f ? (int64_t)n : 0;
}

/* room for `count` samples in a thread's buffer; 0 (and the job marked failed) when memory ran out */
static int reserve(const Job *job, Sample **buffer, int64_t *capacity, int64_t count) {
    if (count <= *capacity) return 1;
    Sample *more = realloc(*buffer, (size_t)count * sizeof(Sample));
    if (more == NULL) {
        ((Job *)job)->failed = 1;
        return 0;
    }
    *buffer = more;
    *capacity = count;
    return 1;
}

static void render_ray(const Job *job, int64_t r, Sample **buffer, int64_t *capacity) {
    const float *o = job->origins + 3 * r, *d = job->directions + 3 * r;
    const float near = job->near[r], far = job->far[r], step = job->step;
    float lo;
    const int64_t count = ray_span(job, r, 0.5f, &lo);
    if (!reserve(job, buffer, capacity, count)) return;
    const int64_t m = pass_one(job, r, lo, 0.5f, count, *buffer);

    /* pass 2: weights of the kept samples, colour, depths. The colour's logit is linear in the SH coefficients
     * and the basis is the ray's, so each corner's three logits are found once per cell the ray crosses and
     * the samples in the cell interpolate those (the same sum in another order). */
    Sample *s = *buffer;
    const int n_sh = job->n_sh, channels = 3 * job->n_sh;
    float basis[9];
    sh_basis(d, n_sh, basis);
    double acc = 0.0, depth_sum = 0.0, rgb[3] = {0.0, 0.0, 0.0};
    int64_t cell = -1;
    float corner_logits[8][3];
    double before = 0.0;
    for (int64_t i = 0; i < m; i++) {
        const float trans = expf((float)(-before));
        const float w = trans * (1.0f - expf(-s[i].optical));
        s[i].trans = trans;
        s[i].w = w;
        before += s[i].optical;
        acc += w;
        depth_sum += (double)w * s[i].t;
        if (w > job->colour_min_weight) {
            const float p[3] = {o[0] + d[0] * s[i].t, o[1] + d[1] * s[i].t, o[2] + d[2] * s[i].t};
            float u[3], f[3], cw[8];
            int64_t index[8];
            grid_coords(job, p, u);
            const int64_t first = cell_of(job, u, f);
            corner_weights(job, f, first, index, cw);
            if (first != cell) {
                cell = first;
                for (int c = 0; c < 8; c++) {
                    const float *row = job->colour + index[c] * channels;
                    for (int col = 0; col < 3; col++) {
                        float logit = 0.0f;
                        for (int k = 0; k < n_sh; k++) logit += row[col * n_sh + k] * basis[k];
                        corner_logits[c][col] = logit;
                    }
                }
            }
            for (int col = 0; col < 3; col++) {
                float logit = 0.0f;
                for (int c = 0; c < 8; c++) logit += cw[c] * corner_logits[c][col];
                rgb[col] += (double)w * sigmoid(logit);
            }
        }
    }
    const float accf = (float)acc;
    for (int col = 0; col < 3; col++)
        job->rgb[3 * r + col] = (float)rgb[col] + (1.0f - accf) * job->background[3 * r + col];
    float depth = accf > 1e-6f ? (float)(depth_sum / (accf > 1e-6f ? accf : 1e-6f)) : far;
    depth = depth < near ? near : (depth > far ? far : depth);

    /* the median (interpolated inside its sample) and the quartiles of the termination distance */
    float median = INFINITY, q25 = INFINITY, q75 = INFINITY;
    double cum = 0.0;
    for (int64_t i = 0; i < m; i++) {
        const float trans = s[i].trans, w = s[i].w;
        const float inclusive = (float)cum + w;
        cum += w;
        if (q25 == INFINITY && inclusive >= 0.25f * accf - 1e-12f) q25 = s[i].t;
        if (q75 == INFINITY && inclusive >= 0.75f * accf - 1e-12f) q75 = s[i].t;
        if (median == INFINITY && inclusive >= 0.5f) {
            const float sigma = s[i].sigma > 1e-10f ? s[i].sigma : 1e-10f;
            float inside = logf(2.0f * trans) / sigma;
            inside = inside < 0.0f ? 0.0f : inside;
            median = s[i].t - 0.5f * step + (inside < step ? inside : step);
        }
    }
    if (!(accf > 1e-6f) || q25 == INFINITY) q25 = far;
    if (!(accf > 1e-6f) || q75 == INFINITY) q75 = far;
    job->accumulation[r] = accf;
    job->depth[r] = depth;
    job->depth_median[r] = median == INFINITY ? far : median;
    job->depth_spread[r] = q75 - q25;
    job->samples[r] = m;
}

/* marching for training: the samples pass 1 keeps, their distances into t_out from offsets[r], their number */
static void march_ray(const Job *job, int64_t r, Sample **buffer, int64_t *capacity) {
    float lo;
    int64_t count = ray_span(job, r, job->jitter[r], &lo);
    const int64_t room = job->offsets[r + 1] - job->offsets[r];
    if (count > room) count = room;
    if (!reserve(job, buffer, capacity, count)) return;
    const int64_t m = pass_one(job, r, lo, job->jitter[r], count, *buffer);
    float *out = job->t_out + job->offsets[r];
    for (int64_t i = 0; i < m; i++) out[i] = (*buffer)[i].t;
    job->samples[r] = m;
}

static void *worker(void *arg) {
    Job *job = (Job *)arg;
    int64_t capacity = 1024;
    Sample *buffer = malloc((size_t)capacity * sizeof(Sample));
    if (buffer == NULL) {
        job->failed = 1;
        return NULL;
    }
    for (;;) {
        int64_t start = atomic_fetch_add(&job->next, BLOCK);
        if (start >= job->n_rays || job->failed) break;
        int64_t end = start + BLOCK < job->n_rays ? start + BLOCK : job->n_rays;
        for (int64_t r = start; r < end; r++) {
            if (job->t_out != NULL)
                march_ray(job, r, &buffer, &capacity);
            else
                render_ray(job, r, &buffer, &capacity);
        }
    }
    free(buffer);
    return NULL;
}

static void set_boxes(Job *job, const int64_t *shape, const float *box_min, const float *box_max,
                      const float *occupied_box) {
    for (int a = 0; a < 3; a++) {
        job->shape[a] = shape[a];
        job->block_shape[a] = (shape[a] + job->block - 1) / job->block;
        job->box_min[a] = box_min[a];
        job->box_max[a] = box_max[a];
        job->occupied_min[a] = occupied_box[a];
        job->occupied_max[a] = occupied_box[3 + a];
    }
}

/* the job's rays over `threads` threads (the caller's among them); 0, or 1 when memory ran out */
static int run(Job *job, int threads) {
    atomic_init(&job->next, 0);
    if (threads < 1) threads = 1;
    if (threads > 64) threads = 64;
    pthread_t ids[64];
    int started = 0;
    for (int i = 1; i < threads; i++) {
        if (pthread_create(&ids[started], NULL, worker, job) != 0) break;
        started++;
    }
    worker(job);
    for (int i = 0; i < started; i++) pthread_join(ids[i], NULL);
    return job->failed ? 1 : 0;
}

/* Rendering: outputs per ray. Returns 0 on success, 1 when memory ran out, 2 for a bad argument. */
int nerftwin_render_grid(int64_t n_rays, const float *origins, const float *directions, const float *near,
                         const float *far, const float *background, const float *density, const float *colour,
                         int n_sh, const uint8_t *occupancy, const int64_t *shape, const uint8_t *blocks,
                         int64_t block, const float *box_min,
                         const float *box_max, const float *occupied_box, float step, float shift, float unit,
                         float termination, float colour_min_weight, float *rgb, float *accumulation, float *depth,
                         float *depth_median, float *depth_spread, int64_t *samples, int threads) {
    if (n_sh != 1 && n_sh != 4 && n_sh != 9) return 2;
    if (block < 1) return 2;
    for (int a = 0; a < 3; a++)
        if (shape[a] < 2) return 2;
    Job job = {.n_rays = n_rays, .origins = origins, .directions = directions, .near = near, .far = far,
               .background = background, .density = density, .colour = colour, .occupancy = occupancy,
               .blocks = blocks, .block = block, .n_sh = n_sh, .step = step, .shift = shift, .unit = unit,
               .termination = termination,
               .colour_min_weight = colour_min_weight, .rgb = rgb, .accumulation = accumulation, .depth = depth,
               .depth_median = depth_median, .depth_spread = depth_spread, .samples = samples, .failed = 0};
    set_boxes(&job, shape, box_min, box_max, occupied_box);
    return run(&job, threads);
}

/* The samples training evaluates (pass 1 of the PyTorch path with jitter): for each ray r, the distances of
 * those kept go to t_out[offsets[r]:], their number to kept[r]. offsets (R + 1) leaves each ray room for its
 * ceil((hi - lo) / step - jitter) samples. Returns 0, 1 when memory ran out, 2 for a bad argument. */
int nerftwin_march_grid(int64_t n_rays, const float *origins, const float *directions, const float *near,
                        const float *far, const float *jitter, const float *density, const uint8_t *occupancy,
                        const int64_t *shape, const uint8_t *blocks, int64_t block, const float *box_min,
                        const float *box_max, const float *occupied_box, float step, float shift, float unit,
                        float termination, const int64_t *offsets, float *t_out, int64_t *kept, int threads) {
    if (block < 1) return 2;
    for (int a = 0; a < 3; a++)
        if (shape[a] < 2) return 2;
    Job job = {.n_rays = n_rays, .origins = origins, .directions = directions, .near = near, .far = far,
               .density = density, .occupancy = occupancy, .blocks = blocks, .block = block, .n_sh = 1,
               .step = step, .shift = shift, .unit = unit, .termination = termination, .samples = kept,
               .jitter = jitter, .offsets = offsets, .t_out = t_out, .failed = 0};
    set_boxes(&job, shape, box_min, box_max, occupied_box);
    return run(&job, threads);
}
