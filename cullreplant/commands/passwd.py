"""`cullreplant passwd`: set (or remove) the dashboard's operator or viewer password, stored hashed."""

from __future__ import annotations

import argparse
import getpass
import sys

from cullreplant.commands.common import add_config_option, config_from


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--role", choices=("operator", "viewer"), default="operator",
                        help="operator: may control the machine (default); viewer: may only watch")
    parser.add_argument("--stdin", action="store_true", help="read the password from the first line of stdin (scripts)")
    parser.add_argument("--remove", action="store_true",
                        help="remove the role's password (operator: the dashboard prints a one-time token at start again)")
    parser.add_argument("--file", metavar="PATH", help="password file (default web.password_file)")
    add_config_option(parser)


def run(args: argparse.Namespace) -> int:
    from core.errors import UserError
    from web.passwords import check_new_password, set_password

    path = args.file or config_from(args).web.password_file
    if args.remove:
        set_password(path, args.role, None)
        print(f"{args.role} password removed from {path}")
        return 0
    if args.stdin:
        password = sys.stdin.readline().rstrip("\r\n")
    else:
        password = getpass.getpass(f"new {args.role} password: ")
        check_new_password(password)
        if getpass.getpass("again: ") != password:
            raise UserError("the two passwords differ; nothing was changed")
    set_password(path, args.role, password)
    print(f"{args.role} password set in {path} (scrypt hash); a running dashboard reads it at its next start")
    return 0
