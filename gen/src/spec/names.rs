//! The naming rule of SCHEMA.md: `[a-z][a-z0-9]*(_[a-z0-9]+)*`, at most 48 characters, not a
//! reserved word of Verilog, SystemVerilog, VHDL or C.

/// Longest allowed name.
pub(crate) const MAX_NAME_LEN: usize = 48;

/// Verilog-2005 (IEEE 1364-2005) keywords.
const VERILOG: &[&str] = &[
    "always",
    "and",
    "assign",
    "automatic",
    "begin",
    "buf",
    "bufif0",
    "bufif1",
    "case",
    "casex",
    "casez",
    "cell",
    "cmos",
    "config",
    "deassign",
    "default",
    "defparam",
    "design",
    "disable",
    "edge",
    "else",
    "end",
    "endcase",
    "endconfig",
    "endfunction",
    "endgenerate",
    "endmodule",
    "endprimitive",
    "endspecify",
    "endtable",
    "endtask",
    "event",
    "for",
    "force",
    "forever",
    "fork",
    "function",
    "generate",
    "genvar",
    "highz0",
    "highz1",
    "if",
    "ifnone",
    "incdir",
    "include",
    "initial",
    "inout",
    "input",
    "instance",
    "integer",
    "join",
    "large",
    "liblist",
    "library",
    "localparam",
    "macromodule",
    "medium",
    "module",
    "nand",
    "negedge",
    "nmos",
    "nor",
    "noshowcancelled",
    "not",
    "notif0",
    "notif1",
    "or",
    "output",
    "parameter",
    "pmos",
    "posedge",
    "primitive",
    "pull0",
    "pull1",
    "pulldown",
    "pullup",
    "pulsestyle_ondetect",
    "pulsestyle_onevent",
    "rcmos",
    "real",
    "realtime",
    "reg",
    "release",
    "repeat",
    "rnmos",
    "rpmos",
    "rtran",
    "rtranif0",
    "rtranif1",
    "scalared",
    "showcancelled",
    "signed",
    "small",
    "specify",
    "specparam",
    "strong0",
    "strong1",
    "supply0",
    "supply1",
    "table",
    "task",
    "time",
    "tran",
    "tranif0",
    "tranif1",
    "tri",
    "tri0",
    "tri1",
    "triand",
    "trior",
    "trireg",
    "unsigned",
    "use",
    "uwire",
    "vectored",
    "wait",
    "wand",
    "weak0",
    "weak1",
    "while",
    "wire",
    "wor",
    "xnor",
    "xor",
];

/// SystemVerilog (IEEE 1800-2017) keywords beyond Verilog-2005.
const SYSTEMVERILOG: &[&str] = &[
    "accept_on",
    "alias",
    "always_comb",
    "always_ff",
    "always_latch",
    "assert",
    "assume",
    "before",
    "bind",
    "bins",
    "binsof",
    "bit",
    "break",
    "byte",
    "chandle",
    "checker",
    "class",
    "clocking",
    "const",
    "constraint",
    "context",
    "continue",
    "cover",
    "covergroup",
    "coverpoint",
    "cross",
    "dist",
    "do",
    "endchecker",
    "endclass",
    "endclocking",
    "endgroup",
    "endinterface",
    "endpackage",
    "endprogram",
    "endproperty",
    "endsequence",
    "enum",
    "eventually",
    "expect",
    "export",
    "extends",
    "extern",
    "final",
    "first_match",
    "foreach",
    "forkjoin",
    "global",
    "iff",
    "ignore_bins",
    "illegal_bins",
    "implements",
    "implies",
    "import",
    "inside",
    "int",
    "interconnect",
    "interface",
    "intersect",
    "join_any",
    "join_none",
    "let",
    "local",
    "logic",
    "longint",
    "matches",
    "modport",
    "nettype",
    "new",
    "nexttime",
    "null",
    "package",
    "packed",
    "priority",
    "program",
    "property",
    "protected",
    "pure",
    "rand",
    "randc",
    "randcase",
    "randsequence",
    "ref",
    "reject_on",
    "restrict",
    "return",
    "s_always",
    "s_eventually",
    "s_nexttime",
    "s_until",
    "s_until_with",
    "sequence",
    "shortint",
    "shortreal",
    "soft",
    "solve",
    "static",
    "string",
    "strong",
    "struct",
    "super",
    "sync_accept_on",
    "sync_reject_on",
    "tagged",
    "this",
    "throughout",
    "timeprecision",
    "timeunit",
    "type",
    "typedef",
    "union",
    "unique",
    "unique0",
    "until",
    "until_with",
    "untyped",
    "var",
    "virtual",
    "void",
    "wait_order",
    "weak",
    "wildcard",
    "with",
    "within",
];

/// VHDL-2008 (IEEE 1076-2008) reserved words.
const VHDL: &[&str] = &[
    "abs",
    "access",
    "after",
    "alias",
    "all",
    "and",
    "architecture",
    "array",
    "assert",
    "assume",
    "assume_guarantee",
    "attribute",
    "begin",
    "block",
    "body",
    "buffer",
    "bus",
    "case",
    "component",
    "configuration",
    "constant",
    "context",
    "cover",
    "default",
    "disconnect",
    "downto",
    "else",
    "elsif",
    "end",
    "entity",
    "exit",
    "fairness",
    "file",
    "for",
    "force",
    "function",
    "generate",
    "generic",
    "group",
    "guarded",
    "if",
    "impure",
    "in",
    "inertial",
    "inout",
    "is",
    "label",
    "library",
    "linkage",
    "literal",
    "loop",
    "map",
    "mod",
    "nand",
    "new",
    "next",
    "nor",
    "not",
    "null",
    "of",
    "on",
    "open",
    "or",
    "others",
    "out",
    "package",
    "parameter",
    "port",
    "postponed",
    "procedure",
    "process",
    "property",
    "protected",
    "pure",
    "range",
    "record",
    "register",
    "reject",
    "release",
    "rem",
    "report",
    "restrict",
    "restrict_guarantee",
    "return",
    "rol",
    "ror",
    "select",
    "sequence",
    "severity",
    "shared",
    "signal",
    "sla",
    "sll",
    "sra",
    "srl",
    "strong",
    "subtype",
    "then",
    "to",
    "transport",
    "type",
    "unaffected",
    "units",
    "until",
    "use",
    "variable",
    "vmode",
    "vprop",
    "vunit",
    "wait",
    "when",
    "while",
    "with",
    "xnor",
    "xor",
];

/// C11 (ISO/IEC 9899:2011) keywords, lower case (the `_Xxx` ones cannot match the rule).
const C11: &[&str] = &[
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
    "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
    "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch", "typedef",
    "union", "unsigned", "void", "volatile", "while",
];

/// The languages in which `name` is reserved (empty if none).
pub(crate) fn reserved_in(name: &str) -> Vec<&'static str> {
    let mut langs = Vec::new();
    if VERILOG.contains(&name) {
        langs.push("Verilog");
    }
    if VERILOG.contains(&name) || SYSTEMVERILOG.contains(&name) {
        langs.push("SystemVerilog");
    }
    if VHDL.contains(&name) {
        langs.push("VHDL");
    }
    if C11.contains(&name) {
        langs.push("C");
    }
    langs
}

/// Checks `name` against the naming rule; on failure returns (message, help).
pub(crate) fn check_name(name: &str) -> Result<(), (String, String)> {
    let rule = "names match [a-z][a-z0-9]*(_[a-z0-9]+)*: lower-case letters, digits and single \
                underscores between them, starting with a letter";
    if name.is_empty() {
        return Err(("is empty".into(), format!("give a name; {rule}")));
    }
    let len = name.chars().count();
    if len > MAX_NAME_LEN {
        return Err((
            format!("`{name}` has {len} characters, more than the {MAX_NAME_LEN} allowed"),
            "shorten it".into(),
        ));
    }
    if let Some(c) = name.chars().find(|c| c.is_ascii_uppercase()) {
        return Err((
            format!("`{name}` contains the upper-case letter `{c}`"),
            format!("use `{}`; {rule}", name.to_ascii_lowercase()),
        ));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '_'))
    {
        return Err((
            format!("`{name}` contains the character {c:?}"),
            format!("{rule} (HDL and C identifiers)"),
        ));
    }
    let first = name.chars().next().unwrap_or('a');
    if !first.is_ascii_lowercase() {
        return Err((
            format!("`{name}` does not start with a letter"),
            rule.into(),
        ));
    }
    if name.contains("__") {
        return Err((
            format!("`{name}` contains a double underscore, which VHDL forbids"),
            format!("use `{}`", collapse_underscores(name)),
        ));
    }
    if name.ends_with('_') {
        return Err((
            format!("`{name}` ends with an underscore, which VHDL forbids"),
            format!("use `{}`", name.trim_end_matches('_')),
        ));
    }
    let langs = reserved_in(name);
    if !langs.is_empty() {
        return Err((
            format!("`{name}` is a reserved word of {}", langs.join(", ")),
            format!("rename it, e.g. `{name}_0` or `my_{name}`"),
        ));
    }
    Ok(())
}

fn collapse_underscores(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    for c in name.chars() {
        if !(c == '_' && out.ends_with('_')) {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rule() {
        for ok in ["a", "x_hat", "y_s1", "a1_2b", "kalman_fusion_gmr_sg", "clk"] {
            assert!(check_name(ok).is_ok(), "{ok}");
        }
        for bad in [
            "", "A", "xHat", "_a", "1a", "a__b", "a_", "a-b", "module", "entity", "int", "logic",
            "signal",
        ] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
        assert!(check_name(&"a".repeat(48)).is_ok());
        assert!(check_name(&"a".repeat(49)).is_err());
        assert_eq!(
            reserved_in("for"),
            vec!["Verilog", "SystemVerilog", "VHDL", "C"]
        );
    }
}
