#!/usr/bin/python3
"""phasecam(1) from the program's own help text (`phasecam help`): `make man` writes
docs/phasecam.1 with it; tests/test_hw_install.c checks the committed page is current.

usage: gen_man.py PHASECAM_BINARY > phasecam.1

The help text's layout: a title line, a usage line, then one block per command: its synopsis
(lines starting "phasecam ", continued by lines indented more than two spaces), then its
description (lines indented two spaces); after the commands, lines about options and the exit
status. Nothing here is written by hand except the sections the help has no room for (FILES,
SEE ALSO)."""
import subprocess
import sys


def esc(text):
    """troff-safe text: backslashes, hyphens (as minus signs) and a leading dot or quote."""
    t = text.replace("\\", "\\e").replace("-", "\\-")
    if t.startswith((".", "'")):
        t = "\\&" + t
    return t


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: gen_man.py PHASECAM_BINARY")
    exe = sys.argv[1]
    help_text = subprocess.run([exe, "help"], capture_output=True, text=True, check=True).stdout
    version = subprocess.run([exe, "--version"], capture_output=True, text=True,
                             check=True).stdout.split()[-1]
    lines = help_text.rstrip("\n").split("\n")
    title = lines[0]
    summary = title.split(": ", 1)[1] if ": " in title else title
    blocks, tail, current = [], [], None
    for line in lines[1:]:
        if not line.strip() or line.startswith("usage:"):
            current = None
            continue
        if line.startswith("phasecam "):
            # "phasecam --version           the version": the text on the synopsis's line
            syn, gap, what = line.partition("   ")
            if gap and what.strip() and not what.strip().startswith(("[", "(")):
                tail.append((syn.strip(), what.strip()))
                current = None
                continue
            current = {"synopsis": [line.strip()], "text": []}
            blocks.append(current)
        elif current is not None and line.startswith("   "):
            if current["text"]:
                current["text"].append(line.strip())
            else:
                current["synopsis"].append(line.strip())
        elif current is not None and line.startswith("  "):
            current["text"].append(line.strip())
        else:
            current = None
            tail.append((None, line.strip()))

    out = []
    out.append('.TH PHASECAM 1 "" "phasecam %s" "User Commands"' % esc(version))
    out.append(".SH NAME")
    out.append("phasecam \\- %s" % esc(summary))
    out.append(".SH SYNOPSIS")
    for b in blocks:
        out.append(".nf")
        out.append(".B " + esc(b["synopsis"][0]))
        for s in b["synopsis"][1:]:
            out.append("        " + esc(s))
        out.append(".fi")
    out.append(".SH DESCRIPTION")
    out.append(esc(summary[0].upper() + summary[1:]) + ".")
    out.append("Each command is described below; "
               "\\fBphasecam help\\fR \\fICOMMAND\\fR prints one of them.")
    out.append(".SH COMMANDS")
    for b in blocks:
        words = b["synopsis"][0].split()
        name = words[1] + (" " + words[2] if len(words) > 2 and not words[2].startswith("-")
                           else "")
        out.append(".SS " + esc(name))
        out.append(".nf")
        for s in b["synopsis"]:
            out.append(esc(s))
        out.append(".fi")
        out.append(".PP")
        out.append(esc(" ".join(b["text"])))
    out.append(".SH OPTIONS")
    exit_lines = []
    for syn, what in tail:
        if syn:
            out.append(".TP")
            out.append(".B " + esc(syn))
            out.append(esc(what))
        elif what.startswith("Exit status:") or exit_lines:
            exit_lines.append(what)
        else:
            out.append(".PP")
            out.append(esc(what))
    if exit_lines:
        out.append(".SH EXIT STATUS")
        out.append(esc(" ".join(exit_lines).replace("Exit status: ", "", 1)))
    out.append(".SH FILES")
    out.append(".TP")
    out.append(".I /etc/phasecam/*.conf")
    out.append("Board files (PREFIX/etc/phasecam unless PREFIX is /usr): the devices, the geometry, "
               "the exposure bracket, the Modbus address and the reference file "
               "(\\fBreference_file\\fR) of a bench. \\fBmake install\\fR never overwrites one: "
               "a newer shipped version is put beside it as \\fINAME\\fR.conf.dist.")
    out.append(".TP")
    out.append(".I /var/lib/phasecam")
    out.append("Result sets of the systemd unit's \\fBphasecam serve\\fR.")
    out.append(".SH SEE ALSO")
    out.append("In the source tree: README.md, board/README.md (the board keys), "
               "proto/REGISTERS.md (the Modbus register map), docs/.")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    sys.stdout.write(main())
