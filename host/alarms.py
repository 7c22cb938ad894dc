"""The host's own alarms (links and camera, jobs the host had to give up), as a table of data.

The PLC's alarms come over the bus with codes from core.contract.vocabulary.ALARMS and are
recorded under source "plc"; these are what only the host can see, recorded under source
"host" with codes of their own (1000 and up, so the two tables never collide on a screen).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class HostAlarm:
    code: int
    name: str
    text: str  # may hold {placeholders} filled when raised
    clear: str  # what the operator does (or what the host does by itself)


HOST_ALARMS: tuple[HostAlarm, ...] = (
    HostAlarm(1001, "PLC_LINK_LOST", "The machine's controller does not answer since {since}; check its power and cable",
              "the host and this page stay up and retry by themselves, with backoff; once it answers, the line goes on"
              " from the controller's state (the PLC's address and the bus error are under the PLC link)"),
    HostAlarm(1002, "PLC_RESTARTED", "the PLC restarted (state {state}) while tray {tray} was in hand",
              "the tray's record is closed with the reason; home the machine and turn auto on again"),
    HostAlarm(1003, "CAMERA_LOST", "camera {source} does not answer: {error}",
              "the host retries with backoff; check the camera's power, cable and address"),
    HostAlarm(1004, "VERIFY_CAMERA_LOST", "work-station camera {source} does not answer: {error}",
              "trays are checked by the PLC's results only until it answers again"),
    HostAlarm(1005, "ANALYSIS_FAILED", "the picture of capture {capture} could not be analysed: {error}",
              "the tray passes without work and is recorded as closed; check the camera view and the tray spec"),
    HostAlarm(1006, "JOB_REFUSED", "the PLC refused the job for tray {tray}: {result}",
              "the tray is released without work; fix the cause (the message says which) and reset"),
    HostAlarm(1007, "PARAMETER_REFUSED", "the PLC refused parameter {name} = {value}: {error}",
              "set a value the PLC accepts; the applied value stays as it was"),
    HostAlarm(1008, "NO_PICTURE", "tray at the work station (capture {capture}) has no picture",
              "the tray passes without work and is recorded as closed; check the camera trigger"),
    HostAlarm(1009, "REVIEW_NEEDED", "tray {tray} needs a person's look before it is culled: {reason} (picture {image})",
              "open the Images page: correct the cells if need be, then 'Cull as corrected' or 'Let pass'"
              " (cull.review_action = \"pass\" lets such trays pass by themselves)"),
)

BY_NAME = {a.name: a for a in HOST_ALARMS}


def host_alarm(name: str) -> HostAlarm:
    return BY_NAME[name]
