/*
{%- for l in v.header_lines %}
 * {{ l }}
{%- endfor %}
 *
 * Test harness of {{ v.name }} (not part of the library): for every pair of arguments
 * <in.csv> <out.csv>, runs {{ v.name }}_init, then {{ v.name }}_step on every row of the
 * input CSV (raw codes; header = input port names, any order), and writes the output CSV
 * (header = output port names in spec order, decimal raw codes, LF line ends).
 */
#include <errno.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "{{ v.name }}.h"

static const char *const in_names[{{ v.upper }}_N_IN] = {
{%- for p in v.inputs %}
    "{{ p.name }}",
{%- endfor %}
};
static const int64_t in_min[{{ v.upper }}_N_IN] = {
{%- for p in v.inputs %}
    {{ p.min_lit }},
{%- endfor %}
};
static const int64_t in_max[{{ v.upper }}_N_IN] = {
{%- for p in v.inputs %}
    {{ p.max_lit }},
{%- endfor %}
};
static const char *const out_names[{{ v.upper }}_N_OUT] = {
{%- for p in v.outputs %}
    "{{ p.name }}",
{%- endfor %}
};

static char line[1 << 16];

/* Strips the line end; returns 0 if the line did not fit the buffer. */
static int chomp(char *l)
{
    size_t n = strlen(l);
    if (n > 0 && l[n - 1] != '\n' && n + 1 >= sizeof line) {
        return 0;
    }
    while (n > 0 && (l[n - 1] == '\n' || l[n - 1] == '\r')) {
        l[--n] = '\0';
    }
    return 1;
}

static int run(const char *in_path, const char *out_path)
{
    FILE *fi;
    FILE *fo;
    int col_port[{{ v.upper }}_N_IN];
    int seen[{{ v.upper }}_N_IN];
    int ncol = 0;
    int i;
    long row = 1;
    char *tok;
    {{ v.name }}_state st;
    {{ v.port_t }} in[{{ v.upper }}_N_IN];
    {{ v.port_t }} out[{{ v.upper }}_N_OUT];

    fi = fopen(in_path, "r");
    if (fi == NULL) {
        fprintf(stderr, "%s: cannot open: %s\n", in_path, strerror(errno));
        return 1;
    }
    if (fgets(line, sizeof line, fi) == NULL || !chomp(line)) {
        fprintf(stderr, "%s: no header\n", in_path);
        fclose(fi);
        return 1;
    }
    for (i = 0; i < {{ v.upper }}_N_IN; i++) {
        seen[i] = 0;
    }
    for (tok = strtok(line, ","); tok != NULL; tok = strtok(NULL, ",")) {
        int found = -1;
        while (*tok == ' ') {
            tok++;
        }
        for (i = 0; i < {{ v.upper }}_N_IN; i++) {
            if (strcmp(tok, in_names[i]) == 0) {
                found = i;
            }
        }
        if (found < 0 || seen[found] || ncol >= {{ v.upper }}_N_IN) {
            fprintf(stderr, "%s: unknown or duplicate column `%s`\n", in_path, tok);
            fclose(fi);
            return 1;
        }
        seen[found] = 1;
        col_port[ncol++] = found;
    }
    if (ncol != {{ v.upper }}_N_IN) {
        fprintf(stderr, "%s: %d columns, expected %d\n", in_path, ncol, {{ v.upper }}_N_IN);
        fclose(fi);
        return 1;
    }
    fo = fopen(out_path, "w");
    if (fo == NULL) {
        fprintf(stderr, "%s: cannot create: %s\n", out_path, strerror(errno));
        fclose(fi);
        return 1;
    }
    for (i = 0; i < {{ v.upper }}_N_OUT; i++) {
        fprintf(fo, "%s%s", i ? "," : "", out_names[i]);
    }
    fputc('\n', fo);
    {{ v.name }}_init(&st);
    while (fgets(line, sizeof line, fi) != NULL) {
        char *p = line;
        row++;
        if (!chomp(line)) {
            fprintf(stderr, "%s: row %ld too long\n", in_path, row);
            fclose(fi);
            fclose(fo);
            return 1;
        }
        if (line[0] == '\0') {
            continue;
        }
        for (i = 0; i < ncol; i++) {
            char *end;
            long long x;
            errno = 0;
            x = strtoll(p, &end, 10);
            if (errno != 0 || end == p || (*end != ',' && *end != '\0')
                || (i + 1 < ncol) != (*end == ',') || x < in_min[col_port[i]]
                || x > in_max[col_port[i]]) {
                fprintf(stderr, "%s: row %ld, column %s: not a code of the port's format\n",
                        in_path, row, in_names[col_port[i]]);
                fclose(fi);
                fclose(fo);
                return 1;
            }
            in[col_port[i]] = ({{ v.port_t }})x;
            p = end + 1;
        }
        {{ v.name }}_step(&st, in, out);
        for (i = 0; i < {{ v.upper }}_N_OUT; i++) {
            fprintf(fo, "%s%" PRId64, i ? "," : "", (int64_t)out[i]);
        }
        fputc('\n', fo);
    }
    fclose(fi);
    if (fclose(fo) != 0) {
        fprintf(stderr, "%s: write failed\n", out_path);
        return 1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    int k;
    if (argc < 3 || argc % 2 != 1) {
        fprintf(stderr, "usage: %s <in.csv> <out.csv> [<in.csv> <out.csv> ...]\n", argv[0]);
        return 2;
    }
    for (k = 1; k + 1 < argc; k += 2) {
        if (run(argv[k], argv[k + 1]) != 0) {
            return 1;
        }
    }
    return 0;
}
