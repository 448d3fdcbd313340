"""Which element rests on which, read from the design meshes (the load path rule (f) of the rules follows)."""

import trimesh

from progress_pipeline.method.resting import resting_pairs
from progress_pipeline.model import ElementMesh


def box(name, lo, hi):
    mesh = trimesh.creation.box(bounds=[lo, hi])
    return ElementMesh(name, mesh.vertices, mesh.faces)


ABUTMENT = box("Abutment", (0, 0, 0), (1.5, 10, 3))  # seat at z = 3
DECK = box("Deck", (1.0, 0, 3), (13, 10, 3.6))  # its end bears on the seat, 0.5 m of it
PARAPET = box("Parapet", (1.0, 0, 3.6), (13, 0.4, 4.6))  # on the deck's edge
WINGWALL = box("Wingwall", (-3, -0.4, 0), (1.5, 0, 3))  # beside the abutment, touching its side
FLOATING = box("Sign", (2, 2, 4.0), (3, 3, 4.5))  # 0.4 m above the deck


def test_a_deck_on_a_seat_and_a_parapet_on_the_deck_rest_a_wall_beside_or_a_sign_above_do_not():
    elements = [ABUTMENT, DECK, PARAPET, WINGWALL, FLOATING]
    pairs = [("Abutment", "Deck"), ("Deck", "Parapet"), ("Abutment", "Wingwall"), ("Deck", "Sign"), ("Parapet", "Deck")]
    assert resting_pairs(elements, pairs) == [("Abutment", "Deck"), ("Deck", "Parapet")]


def test_pairs_naming_elements_not_in_the_design_are_left_out():
    assert resting_pairs([ABUTMENT, DECK], [("Abutment", "Deck"), ("Pier", "Deck")]) == [("Abutment", "Deck")]
